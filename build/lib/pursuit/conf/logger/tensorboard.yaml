# torchrl TensorboardLogger: event files under <output dir>/tensorboard/ (needs the `tensorboard` extra).
backend: tensorboard
