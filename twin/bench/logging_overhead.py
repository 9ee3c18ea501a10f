"""What full-rate MCAP logging costs a closed-loop run (a benchmark, not a test).

Two measurements:

- the closed loop (default): the learning controller on a simulated plant for ``duration`` seconds
  of plant time, once with only the in-memory recorder and once with an
  :class:`~twin.io.log.writer.McapRecorder` as well, a few times each; the best wall time of each, the
  added time per step and the file's size. The target: logging adds at most 50 % to a 60-s
  run's wall time.
- the recorders alone (``--recorders``): the rows of one real run (Case I, learning controller, ideal
  sensors) are recorded again by each recorder, ``begin`` to ``end``, once with ``record()`` per row
  and once with ``record_block()`` in blocks of ``--block`` rows (as a loop that computes its steps
  in blocks hands them over); the best of ``--repeats`` wall times per step. This is the logging's
  own cost, without the loop's.

Usage::

    .venv/bin/python -m twin.bench.logging_overhead [--plant analytic|mujoco] [--duration 60] [--repeats 3]
                                           [--engine auto|compiled|python]
    .venv/bin/python -m twin.bench.logging_overhead --recorders [--plant mujoco] [--duration 60] [--block 100]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
import warnings
from pathlib import Path

from controllers.learning import LearningController
from twin.core import params
from twin.core.recording import MemoryRecorder
from twin.core.reference import AxisSignal, Reference
from twin.io.live.sdk_mcap import SdkMcapRecorder
from twin.io.log import McapRecorder, mcap_log
from twin.plants.mujoco_plant import model_xml
from twin.plants.plant_registry import make_plant
from twin.sim import scenarios
from twin.sim.experiment import run_scenario
from twin.sim.loop import run_loop


def _run(plant_kind: str, duration: float, recorders, engine: str = "auto") -> float:

    truth = params.load("paper")
    plant = make_plant(plant_kind, truth, control_period=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        controller = LearningController(params.load("estimated"), 1e-3)
    reference = Reference(AxisSignal("sin", amplitude=math.radians(10), omega=1.0),
                          AxisSignal("cos", amplitude=math.radians(30), omega=0.5))
    try:
        start = time.perf_counter()
        run_loop(plant, controller, reference, duration, recorders=recorders,
                 meta={"scenario": "benchmark", "plant": plant_kind}, engine=engine)
        return time.perf_counter() - start
    finally:
        plant.close()


def measure(plant_kind: str = "analytic", duration: float = 60.0, repeats: int = 3, engine: str = "auto",
            sdk: bool = False) -> dict:
    """Best-of-``repeats`` wall times with and without the MCAP log.

    ``engine`` as in :func:`twin.sim.loop.run_loop`: the compiled loop (``auto``, where it builds) gives
    the recorder its writer thread, the Python loop writes the chunks in the loop's thread.

    ``sdk``: also with the same log written by foxglove-sdk's MCAP writer
    (:class:`twin.io.live.sdk_mcap.SdkMcapRecorder`), interleaved with the other two.

    Returns
    -------
    dict
        ``steps``, ``without_log_s``, ``with_log_s``, ``overhead_fraction``, ``us_per_step``,
        ``file_bytes``; with ``sdk`` also ``sdk_with_log_s``, ``sdk_overhead_fraction``,
        ``sdk_us_per_step``, ``sdk_file_bytes``.
    """
    steps = int(round(duration / 1e-3))
    plain, logged, by_sdk, size, sdk_size = [], [], [], 0, 0

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        sdk_path = Path(tmp) / "sdk.mcap"
        for _ in range(repeats):
            plain.append(_run(plant_kind, duration, (), engine))
            logged.append(_run(plant_kind, duration, mcap_log(path)(params.load("paper")), engine))  # as `run` logs
            size = path.stat().st_size
            if sdk:
                by_sdk.append(_run(plant_kind, duration,
                                   [SdkMcapRecorder(sdk_path, model_xml=model_xml(params.load("paper")))], engine))
                sdk_size = sdk_path.stat().st_size
    a, b = min(plain), min(logged)
    out = {"steps": steps, "without_log_s": a, "with_log_s": b, "overhead_fraction": (b - a) / a,
           "us_per_step": (b - a) / steps * 1e6, "file_bytes": size}
    if sdk:
        c = min(by_sdk)
        out.update({"sdk_with_log_s": c, "sdk_overhead_fraction": (c - a) / a, "sdk_us_per_step": (c - a) / steps * 1e6,
                    "sdk_file_bytes": sdk_size})
    return out


def _time_recorder(make, channels, meta, rows, block: int | None, path: Path | None = None) -> float:
    """Wall time of one recorder from ``begin`` to ``end`` over ``rows``, s (per row, or in blocks).

    ``path``, the recorder's file, is deleted before the clock starts: each repetition writes a new
    file, as a run into a fresh directory does (replacing a 22-MB log instead adds the kernel's
    ~10 ms of freeing the old file's pages to ``begin``).
    """
    if path is not None:
        path.unlink(missing_ok=True)
    rec = make()
    start = time.perf_counter()
    rec.begin(channels, meta)
    if block is None:
        record = rec.record
        for row in rows:
            record(row)
    else:
        record_block = rec.record_block
        for i in range(0, len(rows), block):
            record_block(rows[i:i + block])
    rec.end()
    return time.perf_counter() - start


def measure_recorders(plant_kind: str = "mujoco", duration: float = 60.0, block: int = 100,
                      repeats: int = 3) -> dict:
    """Per-step cost of each recorder on the rows of a real run, per row and in blocks.

    The run is Case I with the learning controller and ideal sensors on ``plant_kind``; its rows
    are recorded again by a :class:`~twin.core.recording.MemoryRecorder` and by an MCAP recorder made as
    ``run`` makes it (:func:`twin.io.log.mcap_log`: the model attached, chunks written in the
    loop's thread), and by an MCAP recorder with a writer thread (as realtime loops log).

    Returns
    -------
    dict
        ``steps``, ``channels``, ``block``, ``file_bytes`` (the MCAP file of the last block run) and,
        per case (``memory/row``, ``memory/block``, ``mcap/row``, ``mcap/block``,
        ``mcap-writer-thread/row``, ``mcap-writer-thread/block``), the best time per step in µs.
    """
    import numpy as np


    recording = run_scenario(scenarios.load("case1"), "learning", plant_kind, duration=duration,
                             realistic=False).recording
    rows = np.ascontiguousarray(recording.data, dtype=np.float64)
    channels, meta = list(recording.channels), dict(recording.meta)
    true_params = params.load(meta.get("params", "paper"))
    out = {"steps": len(rows), "channels": len(channels), "block": block}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        makers = {"memory": lambda: MemoryRecorder(len(rows)),
                  "mcap": lambda: mcap_log(path)(true_params)[0],
                  "mcap-writer-thread": lambda: McapRecorder(path, writes_in_loop=False)}
        for name, make in makers.items():
            for mode, size in (("row", None), ("block", block)):
                best = min(_time_recorder(make, channels, meta, rows, size, path) for _ in range(repeats))
                out[f"{name}/{mode}"] = best / len(rows) * 1e6
                if name == "mcap" and mode == "block":
                    out["file_bytes"] = path.stat().st_size
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m twin.bench.logging_overhead", description=__doc__.split("\n")[0])
    ap.add_argument("--plant", default="analytic", choices=("analytic", "mujoco"))
    ap.add_argument("--duration", type=float, default=60.0, help="plant seconds (default 60)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--engine", default="auto", choices=("auto", "compiled", "python"),
                    help="the loop's engine for the closed-loop measurement (default: auto)")
    ap.add_argument("--recorders", action="store_true",
                    help="time the recorders alone on a real run's rows (per row and in blocks)")
    ap.add_argument("--block", type=int, default=100, help="rows per record_block call (--recorders)")
    ap.add_argument("--sdk", action="store_true",
                    help="closed loop: also write the same log with foxglove-sdk's MCAP writer (the live extra)")
    args = ap.parse_args(argv)
    if args.recorders:
        r = measure_recorders(args.plant, args.duration, args.block, args.repeats)
        print(f"{r['steps']} steps x {r['channels']} channels (Case I, learning, {args.plant}, ideal sensors), "
              f"best of {args.repeats}, us per step (begin to end):")
        for name in ("memory", "mcap", "mcap-writer-thread"):
            print(f"  {name:19s} record() per row {r[name + '/row']:6.2f}   "
                  f"record_block({r['block']}) {r[name + '/block']:6.2f}")
        print(f"  log (mcap, blocks) {r['file_bytes'] / 1e6:.2f} MB")
        return 0
    r = measure(args.plant, args.duration, args.repeats, args.engine, sdk=args.sdk)
    print(f"{r['steps']} steps on the {args.plant} plant ({args.engine} engine): {r['without_log_s']:.2f} s without the log, "
          f"{r['with_log_s']:.2f} s with it (+{100 * r['overhead_fraction']:.1f} %, "
          f"{r['us_per_step']:.1f} us per step); log {r['file_bytes'] / 1e6:.2f} MB")
    if args.sdk:
        print(f"  foxglove-sdk's MCAP writer: {r['sdk_with_log_s']:.2f} s (+{100 * r['sdk_overhead_fraction']:.1f} %, "
              f"{r['sdk_us_per_step']:.1f} us per step); log {r['sdk_file_bytes'] / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
