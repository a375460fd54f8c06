# No run tracker (multires_q.settings.schema.TrackerConfig defaults): the run directory holds everything.
# kind: none                  none, mlflow or tensorboard (the files beside this one)
# uri: null                   mlflow: a tracking URI; null = SQLite in the sweep directory or outputs/
# experiment: null            mlflow: the experiment name; null = the config's name
