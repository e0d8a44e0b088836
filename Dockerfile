FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY engine_core ./engine_core
COPY server ./server
COPY web ./web
COPY examples ./examples
# EXTRAS="[cluster]" adds Dask for the compose cluster profile
ARG EXTRAS=""
RUN pip install --no-cache-dir ".${EXTRAS}"
# Settings come from these variables (and from docker-compose's environment), not from flags,
# so that ENGINEBENCH_HOST / _PORT / _DATA_DIR set at run time take effect.
ENV ENGINEBENCH_DATA_DIR=/data \
    ENGINEBENCH_HOST=0.0.0.0 \
    ENGINEBENCH_PORT=8000 \
    ENGINEBENCH_CACHE_DIR=/data/cache
VOLUME ["/data"]
EXPOSE 8000
CMD ["enginebench", "serve"]
