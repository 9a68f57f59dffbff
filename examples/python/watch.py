#!/usr/bin/env python3
"""Watch a running quadhil session live: its telemetry (docs/PROTOCOL.md, "Telemetry and
status") plotted with matplotlib, position against reference and the error, as it flies.
Without a display (or with --png) it draws into a PNG when the run ends or --seconds pass.

    python3 examples/python/watch.py --session run-1234 --endpoint tcp/127.0.0.1:7447
"""

import argparse
import json
import os
import queue
import sys
import time

import zenoh


def config(args):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{args.router or args.endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def status(session, name, timeout=2.0):
    """The plant's answer to quadhil/<session>/status, or None."""
    for reply in session.get(f"quadhil/{name}/status", timeout=timeout):
        if reply.ok is not None:
            return json.loads(bytes(reply.ok.payload))
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", required=True)
    ap.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="the plant's peer endpoint")
    ap.add_argument("--router", help="a zenoh router to connect to instead")
    ap.add_argument("--png", help="draw into this PNG (default without a display: watch-SESSION.png)")
    ap.add_argument("--seconds", type=float, default=600.0, help="stop watching after this long")
    ap.add_argument("--jsonl", help="also append every telemetry message here, one JSON per line")
    args = ap.parse_args()
    headless = args.png is not None or not os.environ.get("DISPLAY")
    import matplotlib

    if headless:
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    inbox = queue.Queue()
    session = zenoh.open(config(args))
    log = open(args.jsonl, "a") if args.jsonl else None
    try:
        session.declare_subscriber(f"quadhil/{args.session}/telemetry", lambda s: inbox.put(bytes(s.payload)))
        first = status(session, args.session)
        if first:
            print(f"watch.py: {first['scenario']}: {first['state']}, trial {first['trial']}, step {first['step']}", flush=True)
        fig, (ax_pos, ax_err) = plt.subplots(2, 1, figsize=(9, 7))
        t, pos, ref, err = [], [], [], []
        end = time.monotonic() + args.seconds
        last = None
        while time.monotonic() < end:
            try:
                m = json.loads(inbox.get(timeout=0.2))
            except queue.Empty:
                continue
            if log:
                log.write(json.dumps(m) + "\n")
            last = m
            if m["state"] == "running":
                t.append(m["trial"] * 1e6 + m["time"])  # one trace per trial, split below
                pos.append(m["position"])
                ref.append(m["reference"])
                err.append(m["error"])
            if not headless and len(t) % 25 == 0:
                draw(ax_pos, ax_err, t, pos, ref, err, m)
                plt.pause(0.001)
            if m["state"] in ("done", "failed"):
                break
        draw(ax_pos, ax_err, t, pos, ref, err, last)
        if headless:
            out = args.png or f"watch-{args.session}.png"
            fig.savefig(out, dpi=90)
            print(f"watch.py: wrote {out}", flush=True)
        if last:
            print(f"watch.py: {last['state']}: {last['trials_done']} trials, last max error {last['last_trial_max_error']}", flush=True)
        return 0 if last else 1
    finally:
        if log:
            log.close()
        session.close()


def draw(ax_pos, ax_err, t, pos, ref, err, m):
    ax_pos.clear()
    ax_err.clear()
    time_of = [x % 1e6 for x in t]
    for i, name in enumerate("xyz"):
        ax_pos.plot(time_of, [p[i] for p in pos], ".", ms=2, label=name)
        ax_pos.plot(time_of, [r[i] for r in ref], "-", lw=0.8, color="gray")
    ax_pos.set_ylabel("position [m] (gray: reference)")
    ax_pos.legend(loc="upper right")
    ax_err.semilogy(time_of, [max(e, 1e-12) for e in err], ".", ms=2)
    ax_err.set_ylabel("max |position error| [m]")
    ax_err.set_xlabel("time in trial [s]")
    if m:
        ax_pos.set_title(f"{m['scenario']} ({m['session']}): trial {m['trial']}, {m['state']}, {m['steps_per_s']:.0f} steps/s")


if __name__ == "__main__":
    sys.exit(main())
