"""Evaluation: `eval` is the `pursuit-eval` command; its config and suites (`config`), the episode
runner (`evaluate`), the policies it runs (`policies`: checkpoints and scripted baselines), packing
several settings into one batch (`packing`), the statistics (`metrics`) and the tracker of an
evaluation run (`tracker`). Loads checkpoints through `pursuit.training`. Import from the modules."""
