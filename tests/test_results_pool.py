"""``docs/results/pool.py``: the campaign's stage-6 selection rule, on hand-made scores."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest


@pytest.fixture
def pool(load_script: Callable[[str], ModuleType]) -> ModuleType:
    return load_script("docs/results/pool.py")


def _row(pool: ModuleType, name: str, real: list[float], synthetic: float) -> dict[str, object]:
    sets = dict(zip(pool.REAL, real, strict=True))
    sets[pool.SYNTHETIC] = synthetic
    return {"checkpoint": name, "auc_by_set": sets}


def test_the_worst_real_set_ranks_and_the_mean_breaks_ties(
    pool: ModuleType, tmp_path: Path
) -> None:
    rows = [
        # the best mean, but one weak set: ranked by that set (0.50)
        _row(pool, "a/epochs/epoch_001_ema.pt", [0.90, 0.90, 0.90, 0.50], 0.90),
        # worst set 0.6000 (mean 0.64); within 0.1 point of it: worst 0.5995, mean 0.68
        _row(pool, "b/epochs/epoch_002_ema.pt", [0.60, 0.60, 0.60, 0.60], 0.80),
        _row(pool, "c/soup_5_8.pt", [0.5995, 0.80, 0.70, 0.70], 0.60),
        # trained weights of one epoch: never a candidate, however good
        _row(pool, "d/epochs/epoch_003.pt", [0.95, 0.95, 0.95, 0.95], 0.95),
    ]
    path = tmp_path / "scores.json"
    path.write_text(json.dumps(rows))
    candidates = pool.load([path])
    ranked = pool.rank([c for c in candidates if c.averaged])
    assert [c.checkpoint for c in ranked] == [
        "c/soup_5_8.pt",  # tied with b on the worst set, higher mean (0.680 vs 0.640)
        "b/epochs/epoch_002_ema.pt",
        "a/epochs/epoch_001_ema.pt",
    ]
    assert ranked[2].worst == 0.50 and abs(ranked[2].mean - 0.82) < 1e-12


def test_a_later_score_of_a_checkpoint_replaces_the_earlier(
    pool: ModuleType, tmp_path: Path
) -> None:
    first, second = tmp_path / "1.json", tmp_path / "2.json"
    first.write_text(json.dumps([_row(pool, "x_ema.pt", [0.1, 0.1, 0.1, 0.1], 0.1)]))
    second.write_text(json.dumps([_row(pool, "x_ema.pt", [0.7, 0.7, 0.7, 0.7], 0.7)]))
    (candidate,) = pool.load([first, second])
    assert candidate.worst == 0.7


def _errors(pool: ModuleType, per_sequence: dict[str, list[float]]) -> dict[str, object]:
    """Every real set: six re-mounted sequences of 20 frames, or one of 60 (blocks of 10)."""
    errors: dict[str, object] = {}
    for i, name in enumerate(pool.REAL):
        if i % 2:  # a re-mounted set: several sequences
            errors[name] = {f"m{k}": [per_sequence[f"m{k}"][0]] * 20 for k in range(6)}
        else:  # a set as recorded: one sequence
            errors[name] = {"only": [e for k in range(6) for e in [per_sequence[f"m{k}"][0]] * 10]}
    return errors


def test_the_paired_bootstrap_lets_only_a_lead_the_noise_carries_replace(
    pool: ModuleType,
) -> None:
    incumbent = _errors(pool, {f"m{k}": [0.05] for k in range(6)})
    better = _errors(pool, {f"m{k}": [0.02] for k in range(6)})
    same = _errors(pool, {f"m{k}": [0.05] for k in range(6)})
    # better on one sequence, much worse on another: a lead some draws reverse
    mixed = _errors(pool, {"m0": [0.0], "m1": [0.2], **{f"m{k}": [0.05] for k in range(2, 6)}})
    assert pool.paired_lower_bound(better, incumbent, draws=200) > 0.05
    assert pool.paired_lower_bound(same, incumbent, draws=200) == 0.0
    assert pool.paired_lower_bound(mixed, incumbent, draws=200) < 0.0
    other = _errors(pool, {f"m{k}": [0.02] for k in range(6)})
    other[pool.REAL[1]] = {"elsewhere": [0.02] * 20}
    with pytest.raises(ValueError, match="different sequences"):
        pool.paired_lower_bound(other, incumbent, draws=10)


def test_the_stage9_verdict_names_what_it_lacks(pool: ModuleType) -> None:
    incumbent = _errors(pool, {f"m{k}": [0.05] for k in range(6)})
    better = _errors(pool, {f"m{k}": [0.02] for k in range(6)})
    sets = dict.fromkeys((*pool.REAL, pool.SYNTHETIC), 0.6)
    pick = pool.Candidate("b/epochs/epoch_002_ema.pt", sets, better)
    served = pool.Candidate("a/epochs/epoch_001_ema.pt", sets, incumbent)
    unscored = pool.Candidate(served.checkpoint, sets)
    assert "replaces it" in pool.stage9_verdict(pick, [pick, served], served.checkpoint)
    assert "not among the scored" in pool.stage9_verdict(pick, [pick], served.checkpoint)
    assert "--per-frame" in pool.stage9_verdict(pick, [pick, unscored], served.checkpoint)


def test_the_stage9_pick_is_the_best_ranked_candidate_whose_lead_survives(
    pool: ModuleType,
) -> None:
    incumbent = _errors(pool, {f"m{k}": [0.05] for k in range(6)})
    better = _errors(pool, {f"m{k}": [0.02] for k in range(6)})
    mixed = _errors(pool, {"m0": [0.0], "m1": [0.2], **{f"m{k}": [0.05] for k in range(2, 6)}})
    sets = dict.fromkeys((*pool.REAL, pool.SYNTHETIC), 0.6)
    served = pool.Candidate("s/epochs/epoch_005_ema.pt", sets, incumbent)
    # ranked first but its lead does not survive the draws; the second one's does
    first = pool.Candidate("r/epochs/epoch_001_ema.pt", sets, mixed)
    second = pool.Candidate("r/soup_4_6.pt", sets, better)
    winner, bounds = pool.stage9_pick([first, second], served, draws=200)
    assert winner is second
    assert [c for c, _ in bounds] == [first, second]
    assert bounds[0][1] < 0 < bounds[1][1]
    assert pool.stage9_pick([first], served, draws=200)[0] is None
    with pytest.raises(ValueError, match="without --per-frame"):
        pool.stage9_pick([pool.Candidate("r/soup_4_6.pt", sets)], served, draws=10)


def test_the_stage11_rule_reads_only_scores_on_the_wider_re_mounts(
    pool: ModuleType, tmp_path: Path
) -> None:
    narrow = _row(pool, "x/epochs/epoch_001_ema.pt", [0.9, 0.9, 0.9, 0.9], 0.9)
    pool.use_sets("stage11")
    wide = _row(pool, "x/epochs/epoch_001_ema.pt", [0.8, 0.7, 0.8, 0.6], 0.8)
    assert "data_cache/odometry04_remount12_paper" in wide["auc_by_set"]  # type: ignore[operator]
    path = tmp_path / "scores.json"
    path.write_text(json.dumps([wide, narrow]))  # the narrow score is the later one
    (candidate,) = pool.load([path])
    assert candidate.worst == 0.6  # the stage-11 sets' score, not the later narrow one
    pool.use_sets("stage9")
    (candidate,) = pool.load([path])
    assert candidate.worst == 0.9


def test_the_stage14_guard_refuses_a_lead_on_the_worst_set_bought_on_another(
    pool: ModuleType,
) -> None:
    """Constant L_e per set: AUC about (0.25 - e) / 0.25. The candidate lifts the incumbent's worst
    set (0.10 -> 0.05: 0.60 -> 0.80) but drops another (0.05 -> 0.08: 0.80 -> 0.68, still above
    the incumbent's worst): the worst-set rule takes it, the guard does not."""

    def errors(per_set: list[float]) -> dict[str, object]:
        return {
            name: {f"m{k}": [e] * 10 for k in range(3)}
            for name, e in zip(pool.REAL, per_set, strict=True)
        }

    sets = dict.fromkeys((*pool.REAL, pool.SYNTHETIC), 0.6)
    served = pool.Candidate("s/epochs/epoch_002_ema.pt", sets, errors([0.05, 0.05, 0.05, 0.10]))
    traded = pool.Candidate("r/epochs/epoch_002_ema.pt", sets, errors([0.08, 0.05, 0.05, 0.05]))
    # 0.4 and 0.8 point lost on the first set (L_e +0.001 and +0.002)
    fair = pool.Candidate("r/epochs/epoch_005_ema.pt", sets, errors([0.051, 0.05, 0.05, 0.07]))
    close = pool.Candidate("r/epochs/epoch_006_ema.pt", sets, errors([0.052, 0.05, 0.05, 0.07]))
    assert pool.stage9_pick([traded], served, draws=100)[0] is traded
    assert pool.stage9_pick([traded], served, draws=100, guarded=True)[0] is None
    failed = pool.guard_failures(traded, served, draws=100)
    assert list(failed) == [pool.REAL[0]]
    assert failed[pool.REAL[0]] == pytest.approx(-0.12, abs=0.005)
    assert pool.guard_failures(fair, served, draws=100) == {}
    assert list(pool.guard_failures(close, served, draws=100)) == [pool.REAL[0]]
    failures: dict[str, dict[str, float]] = {}
    winner, _ = pool.stage9_pick(
        [traded, close, fair], served, draws=100, guarded=True, failures=failures
    )
    assert winner is fair
    assert list(failures) == [traded.checkpoint, close.checkpoint, fair.checkpoint]
    assert failures[fair.checkpoint] == {} and list(failures[close.checkpoint]) == [pool.REAL[0]]
