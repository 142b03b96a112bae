# fraglab sweep service: REST API + supervised workers on the embedded SQLite store.
#
#   docker build -f docker/Dockerfile -t fraglab .
#   docker run -p 127.0.0.1:8000:8000 -v fraglab-data:/data fraglab
#
# The data directory (/data: fraglab.sqlite, token, exports) is a volume; the first
# start creates the write token there and prints it (`docker logs`), or run
# `docker run --rm -v fraglab-data:/data fraglab fraglab token --data /data`.
#
# Two stages: the first builds the sdist and, from it, the wheel (`python -m build`, as
# tests/test_install.py does); the second installs that wheel and nothing of the source tree,
# so the image holds exactly what `pip install fraglab-*.whl` gives a user.
FROM python:3.11-slim AS wheel

ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
RUN pip install "build>=1.2"
COPY pyproject.toml README.md ./
COPY engine engine
COPY service service
COPY cli cli
RUN python -m build --outdir /dist

FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/opt/numba-cache \
    FRAGLAB_DATA=/data

RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin fraglab \
 && mkdir -p /data /opt/numba-cache \
 && chown fraglab:fraglab /data /opt/numba-cache

COPY --from=wheel /dist/*.whl /tmp/wheel/
RUN pip install /tmp/wheel/fraglab-*.whl && rm -r /tmp/wheel

USER fraglab
WORKDIR /home/fraglab
# Compile the Numba kernels once at build time, so workers start warm (PRACTICE.md 2.5).
# Each worker slot has its own cache (NUMBA_CACHE_DIR/worker-N, see service/supervisor.py):
# copy the warm cache into the first slots.
RUN python -c "from fraglab.engine import RealisationSpec, run_realisation; \
run_realisation(RealisationSpec.from_dict({'sample': {'L': 6, 'H': 3}, \
'impact': {'v0': 0.3, 'sound_speed': 1.5}, 'seed': 1}))" \
 && cd /opt/numba-cache && for i in 0 1 2 3; do mkdir -p worker-$i && cp -r $(ls | grep -v '^worker-') worker-$i/; done

VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
  CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=4)" || exit 1

# SIGTERM drains the workers (running tasks finish within --grace or go back to the queue).
STOPSIGNAL SIGTERM
CMD ["fraglab", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2", "--data", "/data"]
