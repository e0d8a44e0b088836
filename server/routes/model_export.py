"""``/api/models/{id}/export.*``: a stored model as JSON, MATLAB .mat or a python-control snippet."""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, Depends, Response

from server.permissions import require
from server.routes import get_service
from server.services import RunService

router = APIRouter(prefix="/api/models", tags=["models"])
Service = Annotated[RunService, Depends(get_service)]


def _attachment(name: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{name}"'}


@router.get("/{model_id}/export.json", response_class=Response, responses={404: {}}, dependencies=[require("viewer")])
def export_model_json(model_id: str, service: Service) -> Response:
    """The stored model document (what ``model_from_dict`` rebuilds)."""
    doc = service.models.get_model(model_id).data
    return Response(json.dumps(doc, indent=1), media_type="application/json", headers=_attachment(f"{model_id}.json"))


@router.get("/{model_id}/export.mat", response_class=Response, responses={404: {}, 422: {}}, dependencies=[require("viewer")])
def export_model_mat(model_id: str, service: Service) -> Response:
    """MATLAB .mat: ``A, B, C, D, Ts`` (SS) or ``num, den`` (TF) or the HW blocks, with offsets and delay."""
    from engine_core import mat_bytes, mat_variables, model_from_dict

    model = model_from_dict(service.models.get_model(model_id).data["model"])
    return Response(
        mat_bytes(mat_variables(model)), media_type="application/x-matlab-data", headers=_attachment(f"{model_id}.mat")
    )


@router.get("/{model_id}/export.py", response_class=Response, responses={404: {}, 422: {}}, dependencies=[require("viewer")])
def export_model_python(model_id: str, service: Service) -> Response:
    """A short Python snippet that rebuilds the model as a python-control system."""
    from engine_core import model_from_dict, python_snippet

    model = model_from_dict(service.models.get_model(model_id).data["model"])
    return Response(python_snippet(model), media_type="text/x-python", headers=_attachment(f"{model_id}.py"))
