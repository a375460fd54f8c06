# No run tracker (the default): the run directory holds everything. The others: mlflow,
# tensorboard (the files beside this one; docs/configuration.md, "Tracking runs").
kind: none
