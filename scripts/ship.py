"""Ship a trained run as the package's model: ``python -m scripts.ship runs/ppo_s0``.

Copies the run's final ``model.zip`` and ``vecnormalize.pkl`` with its ``config.yaml``, ``run.json`` and
``learning_curve.csv`` into ``agents/models/<algorithm>/``, where ``scripts.evaluate --agents ppo,sac`` finds
them. The final model is shipped, not the best evaluation checkpoint, because the normalisation statistics
are saved with the final model.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import agents

FILES = ("model.zip", "vecnormalize.pkl", "config.yaml", "run.json", "learning_curve.csv")


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a run directory of scripts.train")
    args = parser.parse_args(argv)
    missing = [name for name in FILES if not (args.run / name).exists()]
    if missing:
        parser.error(f"{args.run} lacks {missing}: is the run finished?")
    algorithm = json.loads((args.run / "run.json").read_text())["algorithm"]
    target = agents.MODELS_DIR / algorithm
    target.mkdir(parents=True, exist_ok=True)
    for name in FILES:
        shutil.copy2(args.run / name, target / name)
    print(f"shipped {args.run} to {target}")
    return target


if __name__ == "__main__":
    main()
