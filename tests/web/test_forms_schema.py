"""The run forms take their bounds and defaults from the published run schemas, not from hand-typed copies.

Oracle: the JSON schema in /openapi.json, resolved here in Python independently of web/js/schema.js;
every number input of every form must carry the schema's bounds (or, for the run length, the
server's tighter max_run_duration_s) and start at the schema's default unless the page names a preset.
"""

from __future__ import annotations

from typing import Any

import httpx
import pytest

TIMEOUT_MS = 45_000  # a wait, not a timing: a loaded 2-core machine (load 25 in one CI run) needed more than 20 s to load a page
#: Inputs whose starting value the page chooses on purpose (schema.js `preset`), path -> value.
PRESETS = {
    "bench": {
        "initial.throttle_deg": 5,
        "dyno.load.torque_nm": 20,
        "dyno.load.end_s": 8,
        "throttle.offset_deg": 8,
        "throttle.amplitude_deg": 2,
        "throttle.start_s": 1,
        "throttle.duration_s": 8,
        "throttle.start_deg": 5,
        "throttle.end_deg": 15,
        "throttle.end_s": 6,
    }
}
#: Which signal variant a shared field is bounded by on the bench form (schema.js `variant`).
VARIANT = {"throttle": "chirp", "dyno.load": "ramp"}


def _resolve(defs: dict[str, Any], kind: str, path: str, variant: str | None) -> dict[str, Any] | None:
    def deref(n: dict[str, Any]) -> dict[str, Any]:
        while "$ref" in n:
            n = defs[n["$ref"].rsplit("/", 1)[-1]]
        return n

    def options(n: dict[str, Any]) -> list[dict[str, Any]]:
        n = deref(n)
        alts = n.get("oneOf") or n.get("anyOf")
        return [v for v in (deref(a) for a in alts) if v.get("type") != "null"] if alts else [n]

    prop: dict[str, Any] = {"$ref": defs["RunConfig"]["discriminator"]["mapping"][kind]}
    for key in path.split("."):
        have = [v for v in options(prop) if key in v.get("properties", {})]
        if not have:
            return None
        chosen = next((v for v in have if variant and v["properties"].get("type", {}).get("const") == variant), have[0])
        prop = chosen["properties"][key]
    return prop


@pytest.mark.parametrize(
    ("route", "kind"),
    [("bench/batch", "bench"), ("identify", "identification"), ("validate", "validation"), ("cruise", "cruise")],
)
def test_form_bounds_and_defaults_are_the_schemas(page_and_errors, server, route: str, kind: str) -> None:
    page, _ = page_and_errors
    defs = httpx.get(f"{server}/openapi.json").json()["components"]["schemas"]
    limits = httpx.get(f"{server}/api/meta").json()["limits"]
    page.goto(f"/#/{route}")
    page.wait_for_selector(".field input[type=number]", timeout=TIMEOUT_MS)
    inputs = page.evaluate("""[...document.querySelectorAll('.field')].filter(f => f.querySelector(':scope > .input-row > input[type=number]'))
        .map(f => { const i = f.querySelector('input[type=number]'); return [f.dataset.field, i.min, i.max, i.value]; })""")
    assert len(inputs) >= 5
    checked = 0
    for path, lo, hi, value in inputs:
        variant = next((v for prefix, v in VARIANT.items() if path.startswith(prefix + ".")), None) if kind == "bench" else None
        prop = _resolve(defs, kind, path, variant)
        if prop is None:
            continue
        leaf = next((a for a in prop.get("anyOf", [prop]) if a.get("type") != "null"), prop)
        want_lo = leaf.get("minimum", leaf.get("exclusiveMinimum"))
        want_hi = leaf.get("maximum", leaf.get("exclusiveMaximum"))
        if path == "duration_s" and kind == "bench":
            want_hi = min(want_hi, limits["max_run_duration_s"])
        if want_hi is not None and want_hi > 2**53:
            want_hi = 2**53 - 1  # the largest integer a browser holds exactly
        if want_lo is not None:
            assert float(lo) == pytest.approx(want_lo), f"{path}: min {lo} vs schema {want_lo}"
        if want_hi is not None:
            assert float(hi) == pytest.approx(want_hi), f"{path}: max {hi} vs schema {want_hi}"
        default = prop.get("default", leaf.get("default"))
        want = PRESETS.get(kind, {}).get(path, default)
        if want is not None and value != "":
            assert float(value) == pytest.approx(want), f"{path}: starts at {value}, schema default {want}"
        checked += 1
    assert checked >= 5
