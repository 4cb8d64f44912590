#!/usr/bin/env bash
# The shared MLflow tracking server: run metadata in PostgreSQL, artifacts in an object
# store, proxied by the server (clients need no bucket credentials). deploy/README.md.
#
# Required:
#   MLFLOW_PG_HOST, MLFLOW_PG_USER, MLFLOW_PG_PASSWORD   the tracking database
#   MLFLOW_ARTIFACTS_DESTINATION                         e.g. s3://mrdiff-mlflow/artifacts
# Optional:
#   MLFLOW_PG_PORT (5432), MLFLOW_PG_DB (mlflow)
#   MLFLOW_HOST (0.0.0.0), MLFLOW_PORT (5000), MLFLOW_WORKERS (4)
#   MLFLOW_ALLOWED_HOSTS      Host headers to accept, e.g. mlflow.example.com,mlflow.example.com:5000;
#                             replaces MLflow's default (localhost and private IPs only)
#   MLFLOW_DB_UPGRADE=1       run `mlflow db upgrade` first (after upgrading MLflow)
#   MLFLOW_BIN                the mlflow executable (default: the repo's .venv, else PATH)
# For s3:// the server (only it) needs boto3 and the usual AWS variables:
#   AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_DEFAULT_REGION,
#   MLFLOW_S3_ENDPOINT_URL (MinIO, Ceph, ...: http://minio:9000), MLFLOW_S3_IGNORE_TLS=true
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
if [[ -z ${MLFLOW_BIN:-} ]]; then
  if [[ -x $here/../.venv/bin/mlflow ]]; then MLFLOW_BIN=$here/../.venv/bin/mlflow; else MLFLOW_BIN=mlflow; fi
fi
python=$(dirname "$(command -v "$MLFLOW_BIN")")/python
[[ -x $python ]] || python=python3

missing=()
for var in MLFLOW_PG_HOST MLFLOW_PG_USER MLFLOW_PG_PASSWORD MLFLOW_ARTIFACTS_DESTINATION; do
  [[ -n ${!var:-} ]] || missing+=("$var")
done
if ((${#missing[@]})); then
  echo "mlflow-server.sh: set ${missing[*]} (see the header of $0)" >&2
  exit 2
fi

if [[ $MLFLOW_ARTIFACTS_DESTINATION == s3://* ]] && ! "$python" -c "import boto3" 2>/dev/null; then
  echo "mlflow-server.sh: an s3:// destination needs boto3 beside mlflow: $python -m pip install boto3" >&2
  exit 2
fi

# A password may hold URL-special characters. The driver is named because SQLAlchemy 2.1
# reads a bare postgresql:// as psycopg 3, and the deploy extra installs psycopg2.
password=$("$python" -c 'import sys, urllib.parse; print(urllib.parse.quote(sys.argv[1], safe=""))' \
  "$MLFLOW_PG_PASSWORD")
backend="postgresql+psycopg2://$MLFLOW_PG_USER:$password@$MLFLOW_PG_HOST:${MLFLOW_PG_PORT:-5432}/${MLFLOW_PG_DB:-mlflow}"

if [[ ${MLFLOW_DB_UPGRADE:-0} == 1 ]]; then
  "$MLFLOW_BIN" db upgrade "$backend"
fi

args=(
  --backend-store-uri "$backend"
  --artifacts-destination "$MLFLOW_ARTIFACTS_DESTINATION"
  --serve-artifacts
  --host "${MLFLOW_HOST:-0.0.0.0}"
  --port "${MLFLOW_PORT:-5000}"
  --workers "${MLFLOW_WORKERS:-4}"
)
[[ -z ${MLFLOW_ALLOWED_HOSTS:-} ]] || args+=(--allowed-hosts "$MLFLOW_ALLOWED_HOSTS")

echo "mlflow-server.sh: serving on ${MLFLOW_HOST:-0.0.0.0}:${MLFLOW_PORT:-5000}," \
  "runs in ${MLFLOW_PG_DB:-mlflow}@$MLFLOW_PG_HOST, artifacts in $MLFLOW_ARTIFACTS_DESTINATION" >&2
exec "$MLFLOW_BIN" server "${args[@]}" "$@"
