# syntax=docker/dockerfile:1
# The horizon streaming service: onnxruntime + FastAPI, no torch.
#
#   docker build -t horizon .          # needs models/default.onnx (horizon export)
#   docker run -p 8000:8000 horizon    # then open http://localhost:8000/
#
# Settings come from the environment (HORIZON_MODEL, HORIZON_PORT, HORIZON_API_KEYS, ...; see
# service/settings.py). tests/test_docker_runtime.py builds the same runtime without Docker (a fresh
# venv with only the serve extra, below) and runs the service tests in it: keep the two in step.
ARG PYTHON_IMAGE=python:3.11-slim

# -- build: the project and its serve extra in a venv ------------------------------------------------
FROM ${PYTHON_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY horizon ./horizon
COPY service ./service
COPY clients ./clients
COPY model_export ./model_export
RUN python -m venv /opt/horizon \
    && /opt/horizon/bin/pip install ".[serve]" \
    && /opt/horizon/bin/python -c "import importlib.util as u, sys; sys.exit(u.find_spec('torch') is not None)"

# -- runtime: the venv, the model, a non-root user ------------------------------------------------------
FROM ${PYTHON_IMAGE} AS runtime
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin horizon
COPY --from=build /opt/horizon /opt/horizon
COPY models/default.onnx /opt/models/default.onnx
# The int8 copy (models/default_int8.onnx) is not in the image: it is only ~1.1x faster than fp32 at
# batch 8 (models/MODEL_CARD.md, session 12); COPY it and set HORIZON_MODEL to serve it.
ENV PATH=/opt/horizon/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    HORIZON_MODEL=/opt/models/default.onnx \
    HORIZON_PORT=8000 \
    HORIZON_LOG_JSON=true
USER horizon
WORKDIR /home/horizon
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=3s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('HORIZON_PORT', '8000'), timeout=2)"]
CMD ["horizon", "serve", "--host", "0.0.0.0"]
