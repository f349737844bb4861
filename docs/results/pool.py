"""Rank the selection pool by the stage-6 rule of docs/results/campaign.md, and beside it stage 5's.

Stage 6: candidates are averaged weights only (``--ema`` files, soups); a candidate's score is the
lowest AUC over the four real validation sets, ties (within 0.1 point) broken by the mean of all
five sets; the winner ships if it beats the stage-1 file's score by the same rule. Stage 5's score
(the mean of the five) is printed beside it for comparison.

Reads the scores that ``docs/results/score_candidates.sh`` wrote (``horizon validate --json``),
as copied by ``plot_campaign.py`` to ``docs/results/training/campaign_<run>_scores.json.gz``, plus
any given on the command line, and judges the winner against the stage-1 file's scores
(``training/campaign_stage1_scores.json.gz``)::

    .venv/bin/python docs/results/pool.py [--model default|twin] [EXTRA.json ...]
"""

from __future__ import annotations

import argparse
import gzip
import json
import re
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
TRAINING = HERE / "training"
# The real validation sets a rule reads: stages 5-10 re-mount 0013 twice and 04 six times; from
# stage 11 (docs/results/campaign.md) 0013 eight times and 04 twelve, with other seeds.
RULE_SETS = {
    "stage9": (
        "data_cache/kitti/paper/2011_09_26_drive_0013",
        "data_cache/kitti0013_remount_paper",
        "data_cache/odometry/paper/odometry_04_image_2",
        "data_cache/odometry04_remount_paper",
    ),
    "stage11": (
        "data_cache/kitti/paper/2011_09_26_drive_0013",
        "data_cache/kitti0013_remount8_paper",
        "data_cache/odometry/paper/odometry_04_image_2",
        "data_cache/odometry04_remount12_paper",
    ),
    # stage 18: fresh draws of stage 11's re-mounts (seeds 213 and 204) that no selection had read
    "stage18": (
        "data_cache/kitti/paper/2011_09_26_drive_0013",
        "data_cache/kitti0013_remount8b_paper",
        "data_cache/odometry/paper/odometry_04_image_2",
        "data_cache/odometry04_remount12b_paper",
    ),
}
REAL = RULE_SETS["stage9"]
SYNTHETIC = "data_cache/synth_val"
SHORT = {
    "data_cache/kitti/paper/2011_09_26_drive_0013": "0013",
    "data_cache/kitti0013_remount_paper": "0013 re-m.",
    "data_cache/kitti0013_remount8_paper": "0013 re-m. x8",
    "data_cache/odometry/paper/odometry_04_image_2": "04",
    "data_cache/odometry04_remount_paper": "04 re-m.",
    "data_cache/odometry04_remount12_paper": "04 re-m. x12",
    "data_cache/kitti0013_remount8b_paper": "0013 re-m. x8 (b)",
    "data_cache/odometry04_remount12b_paper": "04 re-m. x12 (b)",
    SYNTHETIC: "synth",
}


def use_sets(rule: str) -> None:
    """Judge by ``rule``'s real validation sets (a key of :data:`RULE_SETS`) from now on."""
    global REAL
    REAL = RULE_SETS[rule]


TIE = 0.001  # 0.1 point of AUC
STAGE1 = {"default": "runs/stage1/default.pt", "twin": "runs/stage1/single.pt"}


# {set: {sequence: [L_e per frame]}}, from `horizon validate --per-frame`
Errors = dict[str, dict[str, list[float]]]


@dataclass(frozen=True)
class Candidate:
    checkpoint: str
    auc_by_set: dict[str, float]
    errors: Errors | None = None

    @property
    def worst(self) -> float:
        return min(self.auc_by_set[name] for name in REAL)

    @property
    def mean(self) -> float:
        return sum(self.auc_by_set[name] for name in (*REAL, SYNTHETIC)) / (len(REAL) + 1)

    @property
    def averaged(self) -> bool:
        """An EMA file or a soup: the stage-6 rule's only candidates."""
        name = Path(self.checkpoint).name
        return name.endswith("_ema.pt") or name.startswith("soup_")


def read_scores(path: Path) -> list[dict]:
    """``horizon validate --json`` rows from ``path``; gzip-compressed when it ends in ``.gz``
    (the committed copies are, issue 32)."""
    data = path.read_bytes()
    return json.loads(gzip.decompress(data) if path.suffix == ".gz" else data)


def load(paths: list[Path]) -> list[Candidate]:
    """Every scored checkpoint in ``paths``, the latest score of each (re-scores replace)."""
    found: dict[str, Candidate] = {}
    for path in paths:
        for row in read_scores(path):
            sets = row["auc_by_set"]
            if all(name in sets for name in (*REAL, SYNTHETIC)):
                found[row["checkpoint"]] = Candidate(row["checkpoint"], sets, row.get("errors"))
    return list(found.values())


def rank(candidates: list[Candidate]) -> list[Candidate]:
    """Best first by the stage-6 rule: the worst real set, then (within 0.1 point) the mean."""
    ordered = sorted(candidates, key=lambda c: (-c.worst, -c.mean))
    # The tie-break: among candidates within TIE of the best worst-set score, the higher mean wins.
    if ordered:
        top = [c for c in ordered if ordered[0].worst - c.worst <= TIE]
        rest = [c for c in ordered if c not in top]
        ordered = sorted(top, key=lambda c: -c.mean) + rest
    return ordered


def paired_lower_bound(
    candidate: Errors,
    incumbent: Errors,
    draws: int = 2000,
    seed: int = 0,
    block: int = 10,
    quantile: float = 0.05,
    sets: tuple[str, ...] | None = None,
) -> float:
    """The ``quantile`` of (candidate minus incumbent) worst-real-set AUC over paired bootstrap
    draws: each draw resamples every real set's sequences with replacement (a set of one sequence:
    its blocks of ``block`` frames), the same draw for both models (stage 9's proposed rule).
    ``sets``: judge the worst of these instead of the rule's real sets (one set: its own lead)."""
    import numpy as np

    from horizon.metrics import horizon_auc

    rng = np.random.default_rng(seed)
    units: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for name in sets or REAL:
        names = sorted(incumbent[name])
        if sorted(candidate[name]) != names:
            raise ValueError(f"{name}: the two models were scored on different sequences")
        pairs = [(np.asarray(candidate[name][n]), np.asarray(incumbent[name][n])) for n in names]
        if len(pairs) == 1:
            a, b = pairs[0]
            pairs = [(a[i : i + block], b[i : i + block]) for i in range(0, len(a), block)]
        units[name] = pairs
    diffs = []
    for _ in range(draws):
        worst_a = worst_b = float("inf")
        for pairs in units.values():
            pick = rng.integers(0, len(pairs), len(pairs))
            worst_a = min(worst_a, horizon_auc(np.concatenate([pairs[i][0] for i in pick])))
            worst_b = min(worst_b, horizon_auc(np.concatenate([pairs[i][1] for i in pick])))
        diffs.append(worst_a - worst_b)
    return float(np.quantile(diffs, quantile))


def stage9_verdict(pick: Candidate, scored: list[Candidate], incumbent: str) -> str:
    """Whether ``pick`` replaces the served ``incumbent`` by the proposed stage-9 rule."""
    served = next((c for c in scored if c.checkpoint == incumbent), None)
    if served is None:
        return f"stage 9: {incumbent} is not among the scored checkpoints"
    if not (served.errors and pick.errors):
        return "stage 9 needs both scored with `horizon validate --per-frame`"
    winner, ((_, bound),) = stage9_pick([pick], served)
    verdict = "replaces it" if winner else "does not replace it"
    return (
        f"paired lead over {incumbent}, 5th percentile: {100 * bound:+.2f} points -> the pick "
        f"{verdict} (stage 9)"
    )


# Stage 14's guard: on every real set the candidate's paired median lead is at least this.
GUARD = -0.005  # -0.5 point of AUC


def guard_failures(
    candidate: Candidate, served: Candidate, draws: int = 2000, guard: float = GUARD
) -> dict[str, float]:
    """The real sets on which ``candidate``'s paired median lead over ``served`` falls below
    ``guard`` (stage 14), with those medians; empty: it passes."""
    assert candidate.errors is not None and served.errors is not None
    medians = {
        name: paired_lower_bound(
            candidate.errors, served.errors, draws=draws, quantile=0.5, sets=(name,)
        )
        for name in REAL
    }
    return {name: m for name, m in medians.items() if m < guard}


def stage9_pick(
    ranked: list[Candidate],
    served: Candidate,
    draws: int = 2000,
    guarded: bool = False,
    failures: dict[str, dict[str, float]] | None = None,
) -> tuple[Candidate | None, list[tuple[Candidate, float]]]:
    """The stage-9 rule: the best-ranked of ``ranked`` whose paired lead over ``served`` has its
    5th percentile above zero (None: the served file stays), and every candidate's bound;
    ``guarded`` (stage 14): the winner must also pass :func:`guard_failures` on every real set,
    which is computed for each candidate whose bound is above zero and, when ``failures`` is
    given, recorded there by checkpoint."""
    if served.errors is None:
        raise ValueError(f"{served.checkpoint}: scored without --per-frame")
    bounds = []
    for c in ranked:
        if c.errors is None:
            raise ValueError(f"{c.checkpoint}: scored without --per-frame")
        bounds.append((c, paired_lower_bound(c.errors, served.errors, draws=draws)))
    winner = None
    for c, bound in bounds:
        if bound <= 0:
            continue
        failed = guard_failures(c, served, draws=draws) if guarded else {}
        if failures is not None and guarded:
            failures[c.checkpoint] = failed
        if not failed and winner is None:
            winner = c
    return winner, bounds


def table(candidates: list[Candidate]) -> str:
    head = [
        "checkpoint",
        *(SHORT[n] for n in (*REAL, SYNTHETIC)),
        "worst real (stage 6)",
        "mean (stage 5)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in candidates:
        cells = [f"{100 * c.auc_by_set[n]:.1f}" for n in (*REAL, SYNTHETIC)]
        lines.append(
            f"| `{c.checkpoint}` | "
            + " | ".join(cells)
            + f" | **{100 * c.worst:.1f}** | {100 * c.mean:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("extra", nargs="*", type=Path, help="more `horizon validate --json` files")
    parser.add_argument("--model", choices=["default", "twin"], default="default")
    parser.add_argument(
        "--incumbent", help="the served checkpoint: print the pick's paired lead over it (stage 9)"
    )
    parser.add_argument(
        "--sets",
        choices=sorted(RULE_SETS),
        default="stage9",
        help="the rule's real validation sets (stage11: the wider re-mounts; stage18: their fresh "
        "draws; score the candidates "
        "and the incumbent on them first)",
    )
    parser.add_argument(
        "--runs",
        nargs="+",
        help="stage 9: only these runs' files are candidates, each judged against --incumbent",
    )
    parser.add_argument(
        "--guard",
        action="store_true",
        help="stage 14: with --runs, the winner's paired median lead must also be at least "
        f"{100 * GUARD:+.1f} point on every real set",
    )
    args = parser.parse_args()
    if args.guard and not args.runs:
        parser.error("--guard applies to the --runs decision; give --runs and --incumbent")
    use_sets(args.sets)
    # stages 5 on (the stage-5 validation sets): _s5, _s5b, _s6 .. _s10 ...
    stage5_on = re.compile(rf"campaign_{args.model}_s([5-9]|\d\d)\D*_scores\.json\.gz")
    files = sorted(p for p in TRAINING.iterdir() if stage5_on.fullmatch(p.name)) + args.extra
    everything = load(files)
    # the stage-1 file's scores on the same sets (`horizon validate`, session 6)
    stage1 = load([TRAINING / "campaign_stage1_scores.json.gz"])
    baseline = [c for c in stage1 if c.checkpoint == STAGE1[args.model]]
    pool = rank([c for c in everything if c.averaged])
    if args.runs:
        if not args.incumbent:
            parser.error("--runs needs --incumbent")
        prefixes = tuple(f"runs/campaign/{run}/" for run in args.runs)
        pool = [c for c in pool if c.checkpoint.startswith(prefixes)]
        print(table(pool))
        served = next((c for c in everything if c.checkpoint == args.incumbent), None)
        if served is None:
            parser.error(f"{args.incumbent} is not among the scored checkpoints")
        failures: dict[str, dict[str, float]] = {}
        winner, bounds = stage9_pick(pool, served, guarded=args.guard, failures=failures)
        print(
            f"\nthe stage-9 rule on the {args.sets} sets"
            + (f", guarded (every set's median lead >= {100 * GUARD:+.1f})" if args.guard else "")
            + f", against {served.checkpoint} (worst real set {100 * served.worst:.2f} %):"
        )
        for c, bound in bounds:
            print(f"  {c.checkpoint}: 5th percentile of the paired lead {100 * bound:+.2f} points")
            for name, median in failures.get(c.checkpoint, {}).items():
                print(f"    guard: {SHORT[name]} median lead {100 * median:+.2f} points")
        print(f"-> {winner.checkpoint} replaces it" if winner else "-> the served file stays")
        return
    print(table(pool))
    if pool:
        best = pool[0]
        print(f"\nstage-6 pick: {best.checkpoint} (worst real set {100 * best.worst:.2f} %)")
        if baseline:
            verdict = "ships" if best.worst > baseline[0].worst else "does not beat stage 1"
            print(f"stage 1: {100 * baseline[0].worst:.2f} % -> the pick {verdict}")
        if args.incumbent and best.checkpoint != args.incumbent:
            print(stage9_verdict(best, everything, args.incumbent))


if __name__ == "__main__":
    main()
