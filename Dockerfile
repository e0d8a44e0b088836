FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY engine_core ./engine_core
COPY server ./server
COPY web ./web
RUN pip install --no-cache-dir .
ENV ENGINEBENCH_DATA_DIR=/data \
    ENGINEBENCH_HOST=0.0.0.0 \
    ENGINEBENCH_PORT=8000 \
    NUMBA_CACHE_DIR=/data/numba-cache
VOLUME ["/data"]
EXPOSE 8000
CMD ["enginebench", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
