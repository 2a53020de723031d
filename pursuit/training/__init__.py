"""Training: `train` is the `pursuit-train` command (the flat recipe), `export` the `pursuit-export`
command; the builders of env, policy, critic and loss (`builders`), the models, the curriculum, the
checkpoint payload, the lr schedules and the training log. Uses the world, the env and the
transforms; knows nothing of evaluation or reporting. Import from the modules."""
