# The one image of docker-compose.yml: the backend, the worker agent, the Ray head and the Ray
# worker nodes all run it. It installs the project from its own files (pyproject.toml and the
# packages beside it) with the server and Ray extras; docs/deploy.md explains the setups.
#
#   docker compose build                     (or: docker build -t swarmdeck .)

# -- the dashboard (frontend/dist), from the lockfile's exact packages ------------------------
FROM node:22-slim AS dashboard
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund --loglevel=error
COPY frontend/ ./
RUN npm run build

# -- the Python side ------------------------------------------------------------------------
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app

# torch==2.13.0, the version pyproject.toml pins. On the development machines pip takes the CPU
# build from a wheel on their disk; a container has no such wheel, so torch comes from PyTorch's
# CPU wheel index instead (no CUDA libraries: a few hundred MB rather than several GB). For GPU
# nodes, build with --build-arg TORCH_INDEX_URL=https://download.pytorch.org/whl/cu128.
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
RUN pip install --index-url "${TORCH_INDEX_URL}" torch==2.13.0

COPY pyproject.toml README.md ./
COPY swarmdeck/ swarmdeck/
COPY db/ db/
COPY backend/ backend/
COPY workers/ workers/
RUN pip install -e '.[server,ray]'
# The backend serves the dashboard from frontend/dist beside its package.
COPY --from=dashboard /src/frontend/dist frontend/dist

# /data: the backend's data dir (checkpoints); /scratch: run folders of the worker and Ray tasks.
RUN useradd --create-home --uid 10001 swarmdeck \
    && mkdir -p /data /scratch \
    && chown swarmdeck:swarmdeck /data /scratch
USER swarmdeck
EXPOSE 8000
CMD ["swarmdeck", "--help"]
