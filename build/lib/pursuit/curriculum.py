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

    A stage is left when the success rate over the last ``window`` finished training episodes
    reaches ``promote_success`` (the window must be full, so a few lucky first episodes never
    promote), or when the stage has consumed ``stage_frames`` frames (0: no frame budget).
    Nothing happens at ``final_stage``.
    """

    def __init__(self, start_stage: int = 1, final_stage: int = 5, promote_success: float = 0.8,
                 window: int = 200, stage_frames: int = 0):
        if start_stage not in STAGES or final_stage not in STAGES or start_stage > final_stage:
            raise ValueError(f"curriculum stages must satisfy 1 <= start <= final <= 5, got "
                             f"{start_stage}..{final_stage}")
        self.final_stage = final_stage
        self.promote_success = promote_success
        self.window = window
        self.stage_frames = stage_frames
        self.stage = start_stage
        self.frames_in_stage = 0
        self.recent: deque[bool] = deque(maxlen=window)
        self.promotions: list[tuple[int, int]] = []  # (total frames at promotion, new stage)
        self.promotion_reasons: list[str] = []  # "success" or "frame budget", one per promotion
        self._frames_total = 0

    @classmethod
    def from_config(cls, cur) -> Curriculum:
        return cls(cur.start_stage, cur.final_stage, cur.promote_success, cur.window, cur.stage_frames)

    @property
    def gate_tau(self) -> float | None:
        """The visibility gate threshold of the current stage (None: no gate)."""
        return STAGES[self.stage][2]

    @property
    def success_rate(self) -> float:
        """Success rate over the recent window (nan before any episode ends)."""
        return sum(self.recent) / len(self.recent) if self.recent else float("nan")

    def record(self, episode_success: torch.Tensor, frames: int) -> bool:
        """Add the outcomes of the episodes that ended in a batch and the batch's frame count.

        Returns True when this call promoted to the next stage.
        """
        self.recent.extend(bool(s) for s in episode_success.reshape(-1).tolist())
        self.frames_in_stage += int(frames)
        self._frames_total += int(frames)
        if self.stage >= self.final_stage:
            return False
        window_full = len(self.recent) == self.window
        succeeded = window_full and self.success_rate >= self.promote_success
        out_of_budget = self.stage_frames > 0 and self.frames_in_stage >= self.stage_frames
        if not (succeeded or out_of_budget):
            return False
        self.stage += 1
        self.frames_in_stage = 0
        self.recent.clear()
        self.promotions.append((self._frames_total, self.stage))
        self.promotion_reasons.append("success" if succeeded else "frame budget")
        return True

    def state_dict(self) -> dict:
        return {
            "stage": self.stage,
            "frames_in_stage": self.frames_in_stage,
            "frames_total": self._frames_total,
            "recent": list(self.recent),
            "promotions": [list(p) for p in self.promotions],
            "promotion_reasons": list(self.promotion_reasons),
        }

    def load_state_dict(self, state: dict) -> None:
        self.stage = int(state["stage"])
        self.frames_in_stage = int(state["frames_in_stage"])
        self._frames_total = int(state["frames_total"])
        self.recent = deque((bool(s) for s in state["recent"]), maxlen=self.window)
        self.promotions = [(int(f), int(s)) for f, s in state["promotions"]]
        unknown = ["unknown"] * len(self.promotions)  # checkpoints from before reasons were kept
        self.promotion_reasons = [str(r) for r in state.get("promotion_reasons", unknown)]


def uncut_episodes(data, steps_before: int, steps_between_resets: float, max_steps: int) -> torch.Tensor:
    """Which episodes that ended in a batch ``[E, T]`` the window may count, as a mask over its
    steps: those that started early enough to finish before the next reset of every sub-env.

    A periodic checkpoint restarts every episode (see pursuit.train), which cuts the running ones.
    Long episodes are cut more often than short ones, so counting every episode that *finished*
    overstates short outcomes (captures, crashes) against timeouts. An episode that started at
    least ``max_steps`` before the next reset finishes whatever its outcome, so counting only
    those is unbiased. ``steps_before``: steps since the last reset before this batch;
    ``steps_between_resets``: steps from that reset to the next (inf without periodic resets).
    Where resets come more often than ``max_steps`` no episode qualifies, and every ended one
    counts (the bias cannot be avoided then).
    """
    done = data.get(("next", "done")).squeeze(-1)
    if steps_between_resets < max_steps:
        return done
    length = data.get(("next", "info", "episode_steps")).squeeze(-1)
    step = steps_before + torch.arange(1, done.shape[-1] + 1, device=done.device)  # steps since reset
    started = step - length
    return done & (started + max_steps <= steps_between_resets)


def in_sub_env_order(outcomes: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    """A period's outcomes, ordered by sub-env index (stable: a sub-env's episodes in time order).

    ``outcomes``: per batch, (flags, sub-env index of each). Where a period ends more episodes than
    the window holds, the window keeps the last ones; in end-time order those would be the long
    episodes (early crashes dropped first), in sub-env order the choice is independent of outcome.
    """
    flags = torch.cat([f for f, _ in outcomes])
    envs = torch.cat([e for _, e in outcomes])
    return flags[torch.sort(envs, stable=True).indices]


class PeriodOutcomes:
    """What the curriculum window gets from each batch: the outcomes of the episodes no periodic
    reset could cut (``uncut_episodes``), a checkpoint period's all at once when it ends (fed as
    they end, its short episodes would come first), in sub-env order (``in_sub_env_order``).

    ``checkpoint_every``: iterations between periodic resets (0: none); ``start``: the iteration
    at which the envs were last reset (the run's start or its resume point).
    """

    def __init__(self, checkpoint_every: int, rollout_steps: int, max_steps: int, start: int = 0):
        self.every, self.rollout_steps, self.max_steps = checkpoint_every, rollout_steps, max_steps
        self.restart(start)

    def restart(self, iteration: int) -> None:
        """The envs were reset after ``iteration``: a new period starts, and ends at the next
        multiple of ``checkpoint_every``."""
        self.reset_iteration = iteration
        every = self.every
        self.next_reset = (iteration // every + 1) * every if every > 0 else float("inf")
        self.period_steps = (self.next_reset - iteration) * self.rollout_steps
        self.pending: list[tuple[torch.Tensor, torch.Tensor]] = []

    def add(self, data, iteration: int) -> tuple[torch.Tensor, int]:
        """Take batch ``iteration`` ``[E, T]``; returns the success flags to record now (empty
        until the period ends) and how many of its episodes were uncut."""
        uncut = uncut_episodes(data, (iteration - 1 - self.reset_iteration) * self.rollout_steps,
                               self.period_steps, self.max_steps)
        self.pending.append((data.get(("next", "info", "success")).squeeze(-1)[uncut], uncut.nonzero()[:, 0]))
        if self.every > 0 and iteration != self.next_reset and self.period_steps >= self.max_steps:
            return self.pending[0][0][:0], int(uncut.sum())
        flags = in_sub_env_order(self.pending)
        self.pending = []
        return flags, int(uncut.sum())
