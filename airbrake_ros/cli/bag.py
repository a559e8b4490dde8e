"""``airbrake bag info|recover|play`` and ``airbrake replay``: the bag subcommands.

``airbrake_ros.cli.main`` adds them with :func:`add_subcommands` and runs them with
:func:`dispatch` (which returns None for commands that are not its own). Every failure is
one line on stderr and a non-zero exit code, never a traceback: 1 for a bag or replay
that fails, 2 for bad arguments (argparse), 130 when interrupted.

Also runnable alone: ``python -m airbrake_ros.cli.bag bag info DIR``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

from airbrake_ros.interface import topics

_EPOCH_2001_NS = 978_307_200 * 1_000_000_000


def add_subcommands(subparsers) -> None:
    """Add ``bag`` (``info``, ``recover``, ``play``) and ``replay`` to an argparse
    subparsers object (the one of ``airbrake``)."""
    bag = subparsers.add_parser("bag", help="inspect, recover and play bags",
                                description="Inspect, recover and play rosbag2 MCAP bags.")
    bag_sub = bag.add_subparsers(dest="bag_command", required=True)

    info = bag_sub.add_parser("info", help="topics, types, counts, duration and rates")
    info.add_argument("directory", help="bag directory (with metadata.yaml)")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.add_argument("--check", action="store_true",
                      help="also read every chunk (CRC, decompression): finds damage inside")

    rec = bag_sub.add_parser(
        "recover", help="close a bag whose recorder was killed (or ran out of disk)",
        description="Rewrite every damaged .mcap file of a bag from its intact records "
                    "and write a metadata.yaml that agrees with the files.")
    rec.add_argument("directory", help="bag directory")
    rec.add_argument("--no-backup", action="store_true",
                     help="delete damaged originals (default: keep them as <file>.orig)")
    rec.add_argument("--force", action="store_true",
                     help="recover although a recorder process seems to be still writing")
    rec.add_argument("--rebuild-metadata", action="store_true",
                     help="rewrite metadata.yaml even when it agrees with the files")

    play = bag_sub.add_parser("play", help="publish a bag again (the bag_player node)")
    play.add_argument("directory", help="bag directory")
    play.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    play.add_argument("--loop", action="store_true", help="start again at the end")
    play.add_argument("--topics", default="", help="comma-separated topics to play")
    play.add_argument("--topic-regex", default="",
                      help="play only the topics matching this regular expression")
    play.add_argument("--exclude-regex", default="",
                      help="never play the topics matching this regular expression")
    play.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                      help="publish topic FROM under the name TO (repeatable)")
    play.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                      help="skip the first S seconds of the bag")
    play.add_argument("--duration", type=float, default=0.0, metavar="S",
                      help="play S seconds (0: to the end)")
    play.add_argument("--clock", action="store_true", help="publish /clock (bag time)")
    play.add_argument("--clock-period", type=float, default=0.01, metavar="S",
                      help="period of the /clock it publishes, in bag time")
    play.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                      help="before playing, wait until every played topic has N subscribers")
    play.add_argument("--domain-id", type=int, default=None,
                      help="ROS_DOMAIN_ID to play into (default: the environment's)")

    rep = subparsers.add_parser(
        "replay", help="replay a recorded experiment into fresh nodes and compare",
        description="Feed the recorded inputs of an experiment into fresh estimator / "
                    "controller nodes and compare what they publish with the record.")
    rep.add_argument("directory", help="bag directory of the recorded experiment")
    rep.add_argument("--nodes", required=True,
                     help="comma-separated executables of this package, e.g. "
                          "kalman_estimator,gs_mpc")
    rep.add_argument("--params-file", action="append", default=[],
                     help="parameter file of the nodes (repeatable; default: the package's "
                          "config files that have a section for each node)")
    rep.add_argument("--mode", choices=("auto", "lockstep", "ordered"), default="auto",
                     help="auto: lockstep when the bag has /clock")
    rep.add_argument("--tolerance", type=float, default=1e-9,
                     help="largest accepted absolute difference (default 1e-9)")
    rep.add_argument("--trigger", default=topics.resolve(topics.CHAMBER_PRESSURE),
                     help="the input whose samples the nodes answer")
    rep.add_argument("--inputs", default="", help="comma-separated (default: from the graph)")
    rep.add_argument("--outputs", default="", help="comma-separated (default: from the graph)")
    rep.add_argument("--late-inputs", default=topics.resolve(topics.VALVE_COMMAND),
                     help="inputs of stamp t sent after the trigger of stamp t")
    rep.add_argument("--ignore-fields", default="compute_time_s,sequence",
                     help="comma-separated field names not compared")
    rep.add_argument("--report", default="", metavar="FILE.json",
                     help="also write the comparison as JSON")
    rep.add_argument("--domain-id", type=int, default=None,
                     help="ROS_DOMAIN_ID of the replay (default: a private one)")
    rep.add_argument("--log-dir", default="", help="node logs (default: a temp directory)")
    rep.add_argument("--step-timeout-s", type=float, default=10.0,
                     help="give up when the nodes have not answered a sample after this")


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _err(message: str) -> int:
    print(f"airbrake: error: {message}", file=sys.stderr, flush=True)
    return 1


def dispatch(args: argparse.Namespace) -> int | None:
    """Run a ``bag`` or ``replay`` command; None when ``args.command`` is another one."""
    command = getattr(args, "command", None)
    try:
        if command == "bag":
            return {"info": _info, "recover": _recover, "play": _play}[args.bag_command](args)
        if command == "replay":
            return _replay(args)
    except KeyboardInterrupt:
        print("airbrake: interrupted", file=sys.stderr)
        return 130
    return None


# --------------------------------------------------------------------------- info
def _time_text(ns: int | None) -> str:
    if ns is None:
        return "-"
    if ns >= _EPOCH_2001_NS:
        stamp = datetime.datetime.fromtimestamp(ns / 1e9, tz=datetime.timezone.utc)
        return f"{stamp.isoformat(timespec='milliseconds')} ({ns / 1e9:.3f} s)"
    return f"{ns / 1e9:.3f} s (simulated time)"


def _qos_text(profiles: list[dict]) -> str:
    if not profiles:
        return "-"
    kinds = sorted({f"{p['reliability']}, {p['durability']}" for p in profiles})
    return " | ".join(kinds) + (f" ({len(profiles)} publishers)" if len(profiles) > 1 else "")


def _size_text(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def format_info(info: dict) -> str:
    lines = [
        f"bag:          {info['path']}",
        "files:        " + ", ".join(f"{name} ({_size_text(size)})"
                                     for name, size in info["file_sizes"].items()),
        f"storage:      mcap ({', '.join(info['chunk_compression']) or 'no'} chunks), "
        f"metadata version {info['version']}, ros_distro {info['ros_distro'] or '-'}",
        f"start:        {_time_text(info['start_ns'])}",
        f"end:          {_time_text(info['end_ns'])}",
        f"duration:     {info['duration_s']:.3f} s",
        f"messages:     {info['message_count']}",
    ]
    if info["custom_data"]:
        lines.append("custom_data:  " + ", ".join(f"{k}={v}" for k, v in
                                                  sorted(info["custom_data"].items())))
    topics = info["topics"]
    wt = max([len(t) for t in topics] + [5])
    wy = max([len(t["type"]) for t in topics.values()] + [4])
    lines.append(f"{'topic'.ljust(wt)}  {'type'.ljust(wy)}  {'count':>7}  {'rate Hz':>9}  "
                 "offered QoS")
    for name, t in sorted(topics.items()):
        rate = "-" if t.get("rate_hz") is None else f"{t['rate_hz']:.2f}"
        lines.append(f"{name.ljust(wt)}  {t['type'].ljust(wy)}  {t['count']:>7}  "
                     f"{rate:>9}  {_qos_text(t['qos'])}")
    return "\n".join(lines)


def _info(args) -> int:
    from airbrake_ros.bag.reader import BagReadError, bag_info

    try:
        info = bag_info(args.directory)
    except BagReadError as exc:
        return _err(str(exc))
    if args.json:
        print(json.dumps(info, indent=2, default=str))
    else:
        print(format_info(info))
    if args.check:
        from airbrake_ros.bag.recover import scan_mcap
        for name in info["file_sizes"]:
            scan = scan_mcap(Path(info["path"]) / name)
            if not scan.complete:
                info["problems"].append(f"{name}: " + "; ".join(scan.problems))
    if info["problems"]:
        for problem in info["problems"]:
            print(f"airbrake: error: {problem}", file=sys.stderr)
        return _err(f"the bag is damaged or metadata.yaml does not agree with the MCAP "
                    f"files: run 'airbrake bag recover {args.directory}'")
    if info["message_count"] == 0:
        return _err(f"bag {info['path']} holds no messages")
    return 0


# --------------------------------------------------------------------------- recover
def _recover(args) -> int:
    from airbrake_ros.bag.reader import BagReadError, bag_info
    from airbrake_ros.bag.recover import RecoveryError, recover_bag

    try:
        report = recover_bag(args.directory, keep_original=not args.no_backup,
                             force=args.force, rebuild_metadata=args.rebuild_metadata)
    except RecoveryError as exc:
        return _err(str(exc))
    except OSError as exc:
        return _err(f"cannot write the recovered bag: {exc}")
    print(report.format())
    try:
        info = bag_info(args.directory)
    except BagReadError as exc:
        return _err(f"the recovered bag does not read back: {exc}")
    if info["problems"]:
        return _err("the recovered bag is inconsistent: " + "; ".join(info["problems"]))
    print("recovered bag reads back: " + ("nothing to do" if not report.changed else
                                          f"{info['message_count']} messages"))
    if info["message_count"] == 0:
        return _err("the recovered bag holds no messages")
    return 0


# --------------------------------------------------------------------------- play
def _yaml_str(value: str) -> str:
    """A YAML single-quoted string, so that ``-p name:=value`` keeps it a string."""
    return "'" + value.replace("'", "''") + "'"


def _play(args) -> int:
    import os

    from airbrake_ros.nodes import bag_player

    params = {"bag_path": _yaml_str(str(Path(args.directory).resolve())),
              "rate": repr(args.rate),
              "loop": "true" if args.loop else "false",
              "start_offset_s": repr(args.start_offset), "duration_s": repr(args.duration),
              "publish_clock": "true" if args.clock else "false",
              "clock_period_s": repr(args.clock_period),
              "wait_for_subscribers": str(args.wait_for_subscribers)}
    ros_args = ["bag_player", "--ros-args"]
    for key, value in params.items():
        ros_args += ["-p", f"{key}:={value}"]
    for key, value in (("topics", _split(args.topics)), ("remap", args.remap)):
        if value:
            ros_args += ["-p", f"{key}:=[{','.join(_yaml_str(v) for v in value)}]"]
    for key, value in (("topic_regex", args.topic_regex),
                       ("exclude_regex", args.exclude_regex)):
        if value:
            ros_args += ["-p", f"{key}:={_yaml_str(value)}"]
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return bag_player.main(ros_args)


# --------------------------------------------------------------------------- replay
def _replay(args) -> int:
    from airbrake_ros.analysis.replay import ReplayError, write_report
    from airbrake_ros.runner.replay import run_replay

    nodes = _split(args.nodes)
    try:
        report = run_replay(
            args.directory, nodes, params_files=[str(Path(f).resolve())
                                                 for f in args.params_file] or None,
            mode=args.mode, tolerance=args.tolerance, trigger=args.trigger,
            inputs=_split(args.inputs) or None, outputs=_split(args.outputs) or None,
            late_inputs=_split(args.late_inputs), ignore_fields=_split(args.ignore_fields),
            domain_id=args.domain_id, log_dir=args.log_dir or None,
            step_timeout_s=args.step_timeout_s,
            log=lambda m: print(m, flush=True))
    except ReplayError as exc:
        return _err(str(exc))
    print(report.format())
    if args.report:
        write_report(report, args.report)
        print(f"replay: report {args.report}")
    return 0 if report.passed else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="airbrake", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    add_subcommands(sub)
    args = parser.parse_args(argv)
    code = dispatch(args)
    return 2 if code is None else code


if __name__ == "__main__":
    raise SystemExit(main())
