# Embedded default instance: SQLite storage under dagster_home/, a bounded run queue, retries.
storage:
  sqlite:
    base_dir:
      env: DAGSTER_HOME     # absolute, so the databases land here whatever the working directory
run_coordinator:
  module: dagster.core.run_coordinator
  class: QueuedRunCoordinator
  config:
    max_concurrent_runs: 2
run_retries:
  enabled: true
  max_retries: 1
telemetry:
  enabled: false
