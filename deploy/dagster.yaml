# Dagster instance for a shared deployment (deploy/README.md): run history, event logs,
# schedules and concurrency slots in PostgreSQL, runs queued and capped.
# Every key is checked against dagster 1.13.27 by tests/test_deploy_postgres.py, which
# runs the pipeline on this very file.

storage:
  postgres:
    postgres_db:
      hostname:
        env: DAGSTER_PG_HOST
      port:
        env: DAGSTER_PG_PORT
      username:
        env: DAGSTER_PG_USER
      password:
        env: DAGSTER_PG_PASSWORD
      db_name:
        env: DAGSTER_PG_DB
      # SQLAlchemy 2.1 maps a bare postgresql:// to psycopg 3; the deploy extra installs
      # psycopg2 (psycopg2-binary), so name the driver.
      scheme: postgresql+psycopg2

# Runs launched from the UI, a schedule or a sensor wait in a queue that the daemon
# (`dagster-daemon run`) drains within the limits below. `dagster asset materialize`
# executes in its own process and does not queue.
run_coordinator:
  module: dagster.core.run_coordinator
  class: QueuedRunCoordinator

concurrency:
  runs:
    # Each run's stages already use every core of the machine they run on.
    max_concurrent_runs: 4
    tag_concurrency_limits:
      # At most two runs per person at a time (launch with the tag mrdiff/user=<name>).
      - key: mrdiff/user
        value:
          applyLimitPerUniqueValue: true
        limit: 2
      # A backfill may not take the whole queue.
      - key: dagster/backfill
        limit: 2
  pools:
    # Steps of an asset that names a pool (`@dg.asset(pool=...)`) claim a slot; a pool
    # nobody has sized (`dagster instance concurrency set POOL N`) gets one slot.
    default_limit: 1
    granularity: op

# Detect run workers that died (a killed pod, a rebooted host) and mark their runs failed.
run_monitoring:
  enabled: true
  start_timeout_seconds: 300
  poll_interval_seconds: 120

telemetry:
  enabled: false
