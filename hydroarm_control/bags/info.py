"""`info BAG`: what a bag holds and which run it is (method and parameters from run_info)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from hydroarm_control.bags.reader import SIM_TIME_LIMIT_NS, Bag


def bag_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A JSON-ready description: files, size, times, topics with counts and rates, run info."""
    with Bag(path) as bag:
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
        }


def format_info(info: dict[str, Any]) -> str:
    lines = [
        f"bag:       {info['bag']}",
        f"files:     {', '.join(info['files'])} ({info['size_bytes'] / 1e6:.2f} MB)",
        f"duration:  {info['duration_s']:.3f} s ({info['clock']} time, "
        f"{info['start_ns'] / 1e9:.3f} .. {info['end_ns'] / 1e9:.3f} s)",
        f"messages:  {info['message_count']}",
    ]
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
