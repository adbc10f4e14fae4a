"""A stand-in tool for the plan tests: writes OUT/best.json, its rate one step up from its start's.

    python plan_tool.py --out DIR [--start FILE] [--fail-once | --fail-early] [--resume] [--wall SECONDS]
        [--seed-rates JSON]

The rate is 0.3, or the ``--start`` file's plus 0.3, or with ``--seed-rates`` (a JSON object of
seeds to rates) the one of ``--seed``; ``--fail-once`` exits 1 the first time it runs
in DIR, after it saved its state (OUT/search_state.json), ``--fail-early`` before; ``--wall`` is the
wall time the result records (default 0.001 s). Every call appends its arguments to OUT/calls.txt.
"""

import argparse
import json
from pathlib import Path

parser = argparse.ArgumentParser()
parser.add_argument("--out", type=Path, required=True)
parser.add_argument("--start", type=Path)
parser.add_argument("--fail-once", action="store_true")
parser.add_argument("--fail-early", action="store_true")
parser.add_argument("--resume", action="store_true")
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--wall", type=float, default=0.001)
parser.add_argument("--seed-rates", type=json.loads)
args, _ = parser.parse_known_args()
args.out.mkdir(parents=True, exist_ok=True)
with (args.out / "calls.txt").open("a") as f:
    f.write(json.dumps({"resume": args.resume, "seed": args.seed, "start": str(args.start)}) + "\n")
if (args.fail_once or args.fail_early) and not (args.out / "failed").exists():
    (args.out / "failed").touch()
    if args.fail_once:
        (args.out / "search_state.json").write_text("{}")
    raise SystemExit(1)
rate = 0.3 + (json.loads(args.start.read_text())["success_rate"] if args.start else 0.0)
if args.seed_rates is not None:
    rate = args.seed_rates[str(args.seed)]
(args.out / "best.json").write_text(json.dumps({"env_steps": 100, "success_rate": rate, "wall_s": args.wall}))
