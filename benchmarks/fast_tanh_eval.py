"""`pursuit-eval` of a checkpoint trained before `model.fast_tanh` with its tanh switched: the same
weights, only the activation's rounding changed (docs/notes/2026-12-24-throughput.md).

    python benchmarks/fast_tanh_eval.py fast checkpoint=models/ours_lite_s0 suite=main episodes=500 \\
        seeds=[0] tracker.backend=csv hydra.run.dir=/tmp/tanh/fast
    python benchmarks/fast_tanh_eval.py torch checkpoint=... hydra.run.dir=/tmp/tanh/torch
    python benchmarks/paired.py /tmp/tanh/fast /tmp/tanh/torch

A stored config without the key reads `builders.LEGACY_DEFAULTS["model.fast_tanh"]` (false);
`fast` sets that default to true for this process, `torch` leaves it. The rest of the command
line is pursuit-eval's.
"""

from __future__ import annotations

import sys

from pursuit.training import builders

if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in ("fast", "torch"):
        raise SystemExit(f"{sys.argv[0]}: the first argument is fast or torch (the tanh to evaluate with), "
                         f"then pursuit-eval's arguments")
    builders.LEGACY_DEFAULTS["model.fast_tanh"] = sys.argv[1] == "fast"
    from pursuit.evaluation.eval import main

    sys.exit(main(sys.argv[2:]))
