"""Issue 39's choice of a validation library for the run records, measured: the time to check
every summary.json of a ten-seed folder, parsed once, with the hand-written checker this
replaced, with pydantic v2 (the one chosen, runs.records.summary) and with msgspec (an
equivalent schema below), and the time to read the whole folder as `sdagger report` does.

    .venv/bin/pip install msgspec   # for the comparison only; not a dependency
    .venv/bin/python scripts/bench_record_validation.py results/paper
    PYTHONPATH=<a checkout of 04ddce8>/src .venv/bin/python scripts/bench_record_validation.py \
        results/paper --old

Prints median seconds over repeats (timings are noisy: compare within one run)."""


import argparse
import json
import statistics
import time
from pathlib import Path


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def msgspec_summary():
    from typing import Annotated

    import msgspec

    Num = Annotated[float, msgspec.Meta(ge=0)]
    Count = Annotated[int, msgspec.Meta(ge=0, le=10**12)]
    Share = Annotated[float, msgspec.Meta(ge=0, le=1)]

    class Struct(msgspec.Struct, forbid_unknown_fields=True):
        pass

    class ClassStats(Struct):
        count: Count
        mean_l2: Num | None
        sigma: Num | None
        n_within: Count
        weakness: Num

    class Detector(Struct):
        precision: Share | None
        recall: Share | None
        auroc: Share | None
        flagged_share: Share | None

    PerClass = msgspec.defstruct("PerClass", [(n, ClassStats) for n in
                                              ("safe", "LL", "HL", "LR", "HR", "LS", "HS")],
                                 forbid_unknown_fields=True)

    class Evaluation(Struct):
        mean_l2: Num
        unsafe_share: Share
        detector: Detector
        offroad_per_km: Num | None
        mean_abs_lateral_m: Num
        distance_m: Num
        per_class: PerClass
        l2_steering: Num | None = None
        l2_speed: Num | None = None
        mean_speed_ms: Num | None = None
        mean_abs_speed_error_ms: Num | None = None
        mean_abs_steering_error_deg: Num | None = None

    class Selection(Struct):
        iteration: Count
        test_mean_l2: dict[str, Num]
        test: dict[str, Evaluation]

    class Stress(Struct):
        mean_l2: Num
        unsafe_share: Share
        offroad_events: Count
        offroad_per_km: Num | None
        mean_abs_lateral_m: Num
        distance_m: Num
        clean_laps: Count
        full_lap_share: Share | None

    class Summary(Struct):
        algo: str
        seed: Count
        protocol: str
        queries_total: Count
        queries_per_iteration: list[Count]
        budget_spent: bool
        capped_iterations: list[Count]
        query_unsafe_share: Share | None
        expert_calls_total: Count
        handovers_total: Count
        best_iteration: Count
        best_val_mean_l2: Num | None
        final_eval_mean_l2: Num | None
        test_mean_l2: dict[str, Num]
        test: dict[str, Evaluation]
        wall_s: Num
        stress: dict[str, Stress] | None = None
        select: str | None = None
        selections: dict[str, Selection] | None = None

    return lambda payload: msgspec.convert(payload, Summary, strict=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("folder", type=Path)
    parser.add_argument("--old", action="store_true", help="the hand-written checker (04ddce8)")
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    paths = sorted(args.folder.glob("*/seed_*/summary.json"))
    payloads = [json.loads(p.read_text()) for p in paths]
    from sdagger_cli.report.read import discover_runs
    from sdagger_cli.runs.records import check_summary

    checkers = {"hand-written (04ddce8)" if args.old else "pydantic": check_summary}
    if not args.old:
        try:
            convert = msgspec_summary()
            checkers["msgspec"] = lambda payload, where: convert(payload)
        except ImportError:
            print("msgspec not installed: its row is skipped")
    print(f"{len(paths)} summary.json files of {args.folder}")
    for name, checker in checkers.items():
        seconds = median_time(lambda c=checker: [c(p, "x") for p in payloads], args.repeats)
        print(f"check every summary ({name}): {seconds * 1e3:.1f} ms, "
              f"{seconds / len(paths) * 1e6:.0f} us a file")
    seconds = median_time(lambda: discover_runs(args.folder), max(3, args.repeats // 5))
    print(f"read the folder as `sdagger report` does (rows, summaries, configs): "
          f"{seconds * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
