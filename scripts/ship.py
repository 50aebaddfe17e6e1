"""Ship a trained run as the package's model: ``python -m scripts.ship runs/ppo_s0 [runs/ppo_s1 ...]``.

Copies the run's final ``model.zip`` and ``vecnormalize.pkl`` with its ``config.yaml``, ``run.json`` and
``learning_curve.csv`` into ``agents/models/<algorithm>/``, where ``scripts.evaluate --agents ppo,sac`` finds
them. The final model is shipped, not the best evaluation checkpoint, because the normalisation statistics
are saved with the final model.

Given several runs of one algorithm (seeds), it ships the one whose last ``--last`` evaluations during
training score highest on average: those episodes come from the training distribution on seeds of their own,
never from the evaluation suites, so choosing by them does not tune on the numbers that get reported.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

import numpy as np

import agents

FILES = ("model.zip", "vecnormalize.pkl", "config.yaml", "run.json", "learning_curve.csv")


def validation_score(run: Path, last: int) -> float:
    """Mean evaluation return of the last ``last`` rows of a run's ``learning_curve.csv``."""
    with (run / "learning_curve.csv").open() as fh:
        returns = [float(row["mean_eval_return"]) for row in csv.DictReader(fh)]
    if not returns:
        raise ValueError(f"{run}/learning_curve.csv has no evaluations")
    return float(np.mean(returns[-last:]))


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="run directories of scripts.train, one algorithm")
    parser.add_argument("--last", type=int, default=10, help="evaluations averaged to choose among several runs")
    args = parser.parse_args(argv)
    if args.last < 1:
        parser.error(f"--last {args.last} must be at least 1")
    for run in args.runs:
        missing = [name for name in FILES if not (run / name).exists()]
        if missing:
            parser.error(f"{run} lacks {missing}: is the run finished?")
    algorithms = {json.loads((run / "run.json").read_text())["algorithm"] for run in args.runs}
    if len(algorithms) != 1:
        parser.error(f"the runs mix algorithms {sorted(algorithms)}: ship one algorithm at a time")
    scores = {run: validation_score(run, args.last) for run in args.runs}
    for run, score in scores.items():
        print(f"{run}: mean of the last {args.last} evaluations {score:.1f}")
    chosen = max(scores, key=scores.__getitem__)
    target = agents.MODELS_DIR / algorithms.pop()
    target.mkdir(parents=True, exist_ok=True)
    for name in FILES:
        shutil.copy2(chosen / name, target / name)
    print(f"shipped {chosen} to {target}")
    return target


if __name__ == "__main__":
    main()
