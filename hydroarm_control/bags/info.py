"""`info BAG`: what a bag holds and which run it is (method and parameters from run_info).

A bag whose MCAP lacks its summary (a killed recorder) is not an error here: `info` shows what
metadata.yaml claims, with status "needs recover" saying that the file does not prove it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from hydroarm_control.bags.errors import TruncatedBagError
from hydroarm_control.bags.metadata import METADATA_FILE, decode_run_info, read_metadata
from hydroarm_control.bags.reader import SIM_TIME_LIMIT_NS, Bag, find_mcap_files

NEEDS_RECOVER = "needs recover"


def bag_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A JSON-ready description: files, size, times, topics with counts and rates, run info,
    and `status`: "complete", or "needs recover" when an MCAP file has no summary (then the
    counts are metadata.yaml's, as last refreshed while recording, not proven by the file)."""
    try:
        bag = Bag(path)
    except TruncatedBagError as err:
        return _truncated_info(Path(path), err)
    with bag:
        duration = bag.duration
        topics = [
            {"name": t.name, "type": t.msgtype, "count": t.count,
             "rate_hz": (t.count - 1) / duration if duration > 0 and t.count > 1 else None}
            for t in bag.topics.values()
        ]
        return {
            "bag": str(bag.path),
            "files": [str(f) for f in bag.files],
            "size_bytes": sum(Path(f).stat().st_size for f in bag.files),
            "start_ns": bag.start_ns,
            "end_ns": bag.end_ns,
            "clock": "sim" if bag.end_ns < SIM_TIME_LIMIT_NS else "wall",
            "duration_s": duration,
            "message_count": bag.message_count,
            "topics": topics,
            "run_info": bag.run_info,
            "ros_distro": bag.ros_distro,
            "status": "complete",
            "problem": _stale(bag),
        }


def _stale(bag: Bag) -> str:
    """What metadata.yaml claims that the MCAP summaries do not show ("" when they agree)."""
    if bag.metadata is None:
        return ""
    claimed = {t.name: t.count for t in bag.metadata.topics}
    actual = {t.name: t.count for t in bag.topics.values()}
    wrong = sorted(n for n in set(claimed) | set(actual)
                   if claimed.get(n, 0) != actual.get(n, 0))
    if not wrong:
        return ""
    n = wrong[0]
    return (f"metadata.yaml counts differ from the MCAP summary on {len(wrong)} topics (e.g. "
            f"{n}: {claimed.get(n, 0)} vs {actual.get(n, 0)}); `hydroarm-bag recover` updates it")


def _truncated_info(path: Path, err: TruncatedBagError) -> dict[str, Any]:
    """info of a bag whose MCAP lacks its summary: what metadata.yaml says, marked unproven."""
    directory, files = find_mcap_files(path)
    meta = read_metadata(directory) if directory and (directory / METADATA_FILE).is_file() \
        else None
    topics = [{"name": t.name, "type": t.msgtype, "count": t.count, "rate_hz": None}
              for t in (meta.topics if meta else ())]
    bag = directory or path
    return {
        "bag": str(path),
        "files": [str(f) for f in files],
        "size_bytes": sum(Path(f).stat().st_size for f in files),
        "start_ns": meta.start_ns if meta else 0,
        "end_ns": meta.end_ns if meta else 0,
        "clock": "sim" if meta and meta.end_ns < SIM_TIME_LIMIT_NS else "wall",
        "duration_s": meta.duration_ns / 1e9 if meta else 0.0,
        "message_count": meta.message_count if meta else 0,
        "topics": topics,
        "run_info": decode_run_info(meta.custom_data) if meta else {},
        "ros_distro": meta.ros_distro if meta else "",
        "status": NEEDS_RECOVER,
        "problem": (f"{' '.join(str(err).split())}. The counts below are metadata.yaml's "
                    f"from its last refresh, not in the MCAP: run `hydroarm-bag recover "
                    f"{bag}`" if meta else " ".join(str(err).split())),
    }


def format_info(info: dict[str, Any]) -> str:
    status = info.get("status", "complete")
    lines = [
        f"bag:       {info['bag']}",
        f"status:    {status}" + (f": {info['problem']}" if info.get("problem") else ""),
        f"files:     {', '.join(info['files'])} ({info['size_bytes'] / 1e6:.2f} MB)",
        f"duration:  {info['duration_s']:.3f} s ({info['clock']} time, "
        f"{info['start_ns'] / 1e9:.3f} .. {info['end_ns'] / 1e9:.3f} s)",
        f"messages:  {info['message_count']}"
        + (" (claimed by metadata.yaml)" if status == NEEDS_RECOVER else ""),
    ]
    if info.get("ros_distro"):
        lines.append(f"distro:    {info['ros_distro']}")
    run = info["run_info"]
    if run:
        method = run.get("method", "?")
        lines.append(f"method:    {method}")
        rest = {k: v for k, v in run.items() if k != "method"}
        for k, v in sorted(rest.items()):
            lines.append(f"  {k}: {v}")
    else:
        lines.append("method:    (no run_info recorded)")
    width = max([len(t["name"]) for t in info["topics"]] + [5])
    twidth = max([len(t["type"]) for t in info["topics"]] + [4])
    lines.append(f"topics:    {len(info['topics'])}")
    for t in info["topics"]:
        rate = f"{t['rate_hz']:.1f} Hz" if t["rate_hz"] else ""
        lines.append(f"  {t['name']:<{width}}  {t['type']:<{twidth}}  {t['count']:>8}  {rate}")
    return "\n".join(lines)
