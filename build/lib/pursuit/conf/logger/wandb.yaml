# Weights & Biases, offline by default: runs land in the Hydra output dir; `wandb sync` uploads them.
backend: wandb
mode: offline
