services:
  enginebench:
    build: .
    image: enginebench:0.1.0
    ports:
      - "8000:8000"
    environment:
      ENGINEBENCH_DATA_DIR: /data
    volumes:
      - enginebench-data:/data
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health')"]
      interval: 30s
      timeout: 5s
      retries: 3

volumes:
  enginebench-data:
