"""Summary of a training run from its log: steps, samples seen, wall time, validation EPE.

    .venv-train/bin/python scripts/train/summary.py models/train/half/log.jsonl

Prints the validation EPE at every validation (or the last --tail of them) and the best; for a
motion-head run (train.py --motion), the validation motion loss instead.
Needs only the standard library.
"""

import argparse
import json


def main(argv=None):
    a = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("log")
    a.add_argument("--tail", type=int, default=10, help="validations listed (the last N)")
    args = a.parse_args(argv)
    with open(args.log) as f:
        recs = [json.loads(line) for line in f if line.strip()]
    train = [r for r in recs if r["kind"] == "train"]
    val = [r for r in recs if r["kind"] == "val"]
    if not train:
        raise SystemExit(f"error: {args.log} has no training records yet")
    # wall time: sum of the gaps between records of one run (a gap over 10 min is a restart)
    times = [r["time"] for r in recs]
    wall = sum(b - a for a, b in zip(times, times[1:]) if 0 <= b - a < 600)
    last = train[-1]
    sps = [r["samples_per_s"] for r in train[-20:]]
    print(f"steps {last['step']}, last train loss {last['loss']:.4f}, batch EPE {last['batch_epe']:.3f}")
    print(f"training wall time {wall / 3600:.2f} h, recent throughput {sum(sps) / len(sps):.1f} samples/s")
    # A motion-head run (train.py --motion) validates the head's loss, not the flow's EPE.
    if val and "val_motion_loss" in val[0]:
        for r in val[-args.tail :]:
            print(f"  step {r['step']:>7}: val motion loss {r['val_motion_loss']:.4f}")
        b = min(val, key=lambda r: r["val_motion_loss"])
        print(f"best val motion loss {b['val_motion_loss']:.4f} at step {b['step']}")
        return
    for r in val[-args.tail :]:
        print(f"  step {r['step']:>7}: val EPE {r['val_epe']:.4f}  val loss {r['val_loss']:.4f}")
    if val:
        b = min(val, key=lambda r: r["val_epe"])
        print(f"best val EPE {b['val_epe']:.4f} at step {b['step']}")


if __name__ == "__main__":
    main()
