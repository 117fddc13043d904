# cspr backend image: builds the C core as the CPython extension and installs the cspr command.
FROM python:3.11-slim-bookworm
RUN apt-get update && apt-get install -y --no-install-recommends gcc make && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/cspr
COPY requirements.txt requirements-dev.txt pyproject.toml setup.py README.md ./
COPY backend ./backend
COPY shared ./shared
RUN pip install --no-cache-dir -r requirements.txt "setuptools==80.9.0" "wheel==0.45.1" \
 && pip install --no-cache-dir --no-build-isolation --no-deps .
ENV CSPR_ROBOTS_DIR=/opt/cspr/shared/robots \
    CSPR_SCHEMAS_DIR=/opt/cspr/shared/schemas
ENTRYPOINT ["cspr"]
CMD ["--help"]
