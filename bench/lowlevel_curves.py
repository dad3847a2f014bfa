"""Reward and end-effector error per PPO iteration from a run's TensorBoard logs.

    .venv/bin/python bench/lowlevel_curves.py RUN_DIR [--every 10]
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--every", type=int, default=10)
    args = parser.parse_args()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(args.run))
    events.Reload()
    tags = events.Tags()["scalars"]
    wanted = [t for t in tags if t.endswith("mean_reward") or "error_ee_pos" in t
              or "error_body_pos" in t or t.endswith("mean_episode_length")]
    series = {t: {e.step: e.value for e in events.Scalars(t)} for t in wanted}
    steps = sorted({s for v in series.values() for s in v})
    print("iteration " + " ".join(f"{t.split('/')[-1]:>22s}" for t in wanted))
    for s in steps[:: args.every] + steps[-1:]:
        print(f"{s:9d} " + " ".join(f"{series[t].get(s, float('nan')):22.4f}" for t in wanted))


if __name__ == "__main__":
    main()
