# The same scalars as tracker=mlflow, as TensorBoard event files in <run dir>/tensorboard/
# (multires_q.reporting.tracker). Browse: tensorboard --logdir <run or sweep dir>.
kind: tensorboard
