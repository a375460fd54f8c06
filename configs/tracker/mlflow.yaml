# Each job as an MLflow run (multires_q.reporting.tracker): the config as params, the success
# curves, composite success, ceiling, states and timings as metrics, figures and summary.json as
# artifacts. A multirun is one experiment in <sweep dir>/mlflow.db; single runs share
# outputs/mlflow.db. Browse: mlflow ui --backend-store-uri sqlite:///<that file> (docs/configuration.md).
kind: mlflow
