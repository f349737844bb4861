"""When a run stops: the hard limits (``--max-minutes``, ``--max-steps``, a signal) and the soft
budget (``--fit-minutes``) that shortens the plan so the schedule still completes."""

from __future__ import annotations


def epochs_that_fit(
    elapsed_s: float, epochs_done: int, planned_epochs: int, budget_s: float
) -> int | None:
    """``--fit-minutes``: the shorter plan when the remaining epochs, at the mean epoch time so
    far, would not fit ``budget_s``; ``None`` when the plan fits (or nothing is known yet).

    At least one more epoch is always planned, so the cosine ends rather than being cut off at a
    high learning rate.
    """
    if not budget_s or not epochs_done or epochs_done >= planned_epochs:
        return None
    per_epoch = elapsed_s / epochs_done
    affordable = int((budget_s - elapsed_s) // per_epoch)
    if epochs_done + affordable >= planned_epochs:
        return None
    return epochs_done + max(affordable, 1)


def stop_reason(
    stop_requested: bool,
    global_step: int,
    elapsed_s: float,
    max_steps: int = 0,
    max_minutes: float = 0.0,
) -> str | None:
    """Why the loop must stop now (resumably), or ``None`` to go on."""
    if stop_requested:
        return "a stop signal"
    if max_steps and global_step >= max_steps:
        return f"--max-steps {max_steps}"
    if max_minutes and elapsed_s >= 60.0 * max_minutes:
        return f"--max-minutes {max_minutes}"
    return None
