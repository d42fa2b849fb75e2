# syntax=docker/dockerfile:1
# rover-harness image: the CLI with every backend extra, CPU only.
#
#   docker build -t rover-harness .
#   docker run --rm --shm-size=2g -v "$PWD/runs:/work/runs" -v "$PWD/keys:/keys:ro" \
#       rover-harness run campaigns/turtlebot_cert.yaml --key /keys/rover.key
#
# Ray keeps its object store in /dev/shm: give the container room there (--shm-size).
# Game ROMs are never part of the image: mount them and import them at run time
# (python -m stable_retro.import /roms). Signing keys are mounted too, never baked in.

ARG PYTHON_VERSION=3.11

FROM python:${PYTHON_VERSION}-slim-bookworm AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
# torch from PyPI on Linux is the CUDA build (several GB); the CPU wheel index keeps the image small.
ENV PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu
RUN python -m venv /opt/rover
ENV PATH=/opt/rover/bin:$PATH
WORKDIR /src
# Dependencies first, so that a source change does not reinstall them.
COPY pyproject.toml constraints.txt README.md ./
COPY harness/_version.py harness/_version.py
RUN mkdir -p backends && touch harness/__init__.py backends/__init__.py \
 && pip install -c constraints.txt ".[all]" \
 && pip uninstall -y rover-harness
COPY harness harness
COPY backends backends
# harness/examples links to these three folders; the wheel holds copies (package data)
COPY specs specs
COPY campaigns campaigns
COPY models models
RUN pip install --no-deps .

FROM python:${PYTHON_VERSION}-slim-bookworm
ENV PATH=/opt/rover/bin:$PATH PYTHONUNBUFFERED=1
RUN useradd --create-home --uid 1000 rover
COPY --from=build /opt/rover /opt/rover
WORKDIR /work
COPY --chown=rover:rover specs specs
COPY --chown=rover:rover campaigns campaigns
COPY --chown=rover:rover models models
USER 1000:1000
ENTRYPOINT ["rover-harness"]
CMD ["--help"]
