"""The training curriculum of SPEC §7: stages 1→5, promotion on recent success or a frame budget,
and the visibility-gate threshold of each stage.

The stage table is :data:`pursuit.env.config.STAGES`; this module only decides *when* to move on.
Its whole state is plain Python values, so it goes into a checkpoint as is.
"""

from __future__ import annotations

from collections import deque

import torch

from pursuit.env.config import STAGES


class Curriculum:
    """Tracks the current stage and decides promotions.

    A stage is left when the success rate over the last ``window`` training episodes begun in it
    reaches ``promote_success``, or when the stage has consumed ``stage_frames`` frames (0: no
    frame budget). Nothing happens at ``final_stage``.

    Promotion by success also needs the window full (a few lucky first episodes never promote)
    and the stage at least ``burn_in`` env steps old. The second is against a bias: all sub-envs
    start together (at the run's start, and on a stage's first episodes as the old ones end), so
    the first episodes to *end* in a stage are its short ones, captures and crashes, and never a
    timeout. Once a stage is ``max_steps`` old (the default burn-in), any episode ending was free
    to run to its time limit, and the outcomes of the episodes that end in a stretch of steps
    estimate the stage's per-episode rates.
    """

    def __init__(self, start_stage: int = 1, final_stage: int = 5, promote_success: float = 0.8,
                 window: int = 200, stage_frames: int = 0, burn_in: int = 0):
        if start_stage not in STAGES or final_stage not in STAGES or start_stage > final_stage:
            raise ValueError(f"curriculum stages must satisfy 1 <= start <= final <= 5, got "
                             f"{start_stage}..{final_stage}")
        self.final_stage = final_stage
        self.promote_success = promote_success
        self.window = window
        self.stage_frames = stage_frames
        self.burn_in = int(burn_in)
        self.stage = start_stage
        self.frames_in_stage = 0
        self.stage_start_step = 0  # env step (the run's clock, shared by every sub-env) it began at
        self.recent: deque[bool] = deque(maxlen=window)
        self.promotions: list[tuple[int, int]] = []  # (total frames at promotion, new stage)
        self.promotion_reasons: list[str] = []  # "success" or "frame budget", one per promotion
        self._frames_total = 0

    @classmethod
    def from_config(cls, cur, burn_in: int = 0) -> Curriculum:
        return cls(cur.start_stage, cur.final_stage, cur.promote_success, cur.window, cur.stage_frames,
                   burn_in)

    @property
    def gate_tau(self) -> float | None:
        """The visibility gate threshold of the current stage (None: no gate)."""
        return STAGES[self.stage][2]

    @property
    def success_rate(self) -> float:
        """Success rate over the recent window (nan before any episode ends)."""
        return sum(self.recent) / len(self.recent) if self.recent else float("nan")

    def record(self, data, steps_before: int) -> bool:
        """Add a training batch ``[E, T]``: the outcomes of the episodes that ended in it and
        began in this stage, and its frames. ``steps_before``: env steps of the run before the
        batch. Returns True when this call promoted to the next stage."""
        done = data.get(("next", "done")).squeeze(-1)
        step = steps_before + torch.arange(1, done.shape[-1] + 1, device=done.device)  # at each end
        started = step - data.get(("next", "info", "episode_steps")).squeeze(-1)
        counted = done & (started >= self.stage_start_step)
        self.recent.extend(data.get(("next", "info", "success")).squeeze(-1)[counted].tolist())
        self.frames_in_stage += data.numel()
        self._frames_total += data.numel()
        now = steps_before + done.shape[-1]
        if self.stage >= self.final_stage:
            return False
        window_full = len(self.recent) == self.window
        burnt_in = now - self.stage_start_step >= self.burn_in
        succeeded = window_full and burnt_in and self.success_rate >= self.promote_success
        out_of_budget = self.stage_frames > 0 and self.frames_in_stage >= self.stage_frames
        if not (succeeded or out_of_budget):
            return False
        self.stage += 1
        self.frames_in_stage = 0
        self.stage_start_step = now
        self.recent.clear()
        self.promotions.append((self._frames_total, self.stage))
        self.promotion_reasons.append("success" if succeeded else "frame budget")
        return True

    def state_dict(self) -> dict:
        return {
            "stage": self.stage,
            "frames_in_stage": self.frames_in_stage,
            "stage_start_step": self.stage_start_step,
            "frames_total": self._frames_total,
            "recent": list(self.recent),
            "promotions": [list(p) for p in self.promotions],
            "promotion_reasons": list(self.promotion_reasons),
        }

    def load_state_dict(self, state: dict) -> None:
        self.stage = int(state["stage"])
        self.frames_in_stage = int(state["frames_in_stage"])
        self.stage_start_step = int(state.get("stage_start_step", 0))  # absent before format 3
        self._frames_total = int(state["frames_total"])
        self.recent = deque((bool(s) for s in state["recent"]), maxlen=self.window)
        self.promotions = [(int(f), int(s)) for f, s in state["promotions"]]
        unknown = ["unknown"] * len(self.promotions)  # checkpoints from before reasons were kept
        self.promotion_reasons = [str(r) for r in state.get("promotion_reasons", unknown)]
