"""rosbag2 `metadata.yaml` (format version 9), written atomically and read back.

`ros2 bag info/play` and rosbags' reader need it; our writer refreshes it while recording so a
crashed recorder leaves a usable one behind, and `recover` rebuilds it from the MCAP file.
Run information (method, parameters) lives in `custom_data` under `RUN_INFO_KEY` as JSON.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from hydroarm_control.bags.errors import BagError, BagWriteError
from hydroarm_control.bags.schemas import QosProfile

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9
RUN_INFO_KEY = "hydroarm.run_info"  # custom_data key holding the run-info JSON object
ROSBAG2_RECORD = "rosbag2"  # rosbag2_storage_mcap's MCAP metadata record name
ROS_DISTRO = "jazzy"


@dataclass(frozen=True)
class TopicRecord:
    """One topic of a bag: name, type, hash, QoS and message count."""

    name: str
    msgtype: str
    rihs01: str = ""
    qos: tuple[QosProfile, ...] = ()
    count: int = 0


@dataclass(frozen=True)
class BagMetadata:
    """The fields of metadata.yaml hydroarm writes and reads (times in ns since the epoch)."""

    files: tuple[str, ...]
    topics: tuple[TopicRecord, ...]
    start_ns: int
    end_ns: int
    compression: str = ""  # chunk compression inside the MCAP ("zstd", "lz4", "")
    custom_data: Mapping[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics)

    @property
    def duration_ns(self) -> int:
        return max(0, self.end_ns - self.start_ns) if self.message_count else 0

    def as_dict(self) -> dict[str, Any]:
        start = self.start_ns if self.message_count else 0
        info = {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": list(self.files),
            "duration": {"nanoseconds": self.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": [q.as_metadata() for q in t.qos],
                        "type_description_hash": t.rihs01,
                    },
                    "message_count": t.count,
                }
                for t in self.topics
            ],
            # Storage-level (chunk) compression is transparent to rosbag2: mode/format stay empty.
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": f,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": self.duration_ns},
                    "message_count": self.message_count,
                }
                for f in self.files
            ],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": self.ros_distro,
        }
        return {"rosbag2_bagfile_information": info}


def rosbag2_record(meta: BagMetadata) -> dict[str, str]:
    """The MCAP metadata record rosbag2_storage_mcap writes (`update_metadata`): name
    ROSBAG2_RECORD, key "serialized_metadata" = the bag metadata YAML without the
    rosbag2_bagfile_information wrapper (what rosbag2's MetadataIo::serialize_metadata gives)."""
    inner = meta.as_dict()["rosbag2_bagfile_information"]
    return {"serialized_metadata": yaml.safe_dump(inner, sort_keys=False)}


def parse_rosbag2_record(fields: Mapping[str, str]) -> dict[str, Any] | None:
    """The bag metadata dict of a "rosbag2" record, None when absent or unreadable."""
    text = fields.get("serialized_metadata", "")
    try:
        data = yaml.safe_load(text) if text else None
    except yaml.YAMLError:
        return None
    if not isinstance(data, dict):
        return None
    if "ROS_DISTRO" in fields and not data.get("ros_distro"):  # older rosbag2 (Iron)
        data["ros_distro"] = fields["ROS_DISTRO"]
    return data


def dump_metadata(meta: BagMetadata) -> str:
    return yaml.safe_dump(meta.as_dict(), sort_keys=False)


def write_metadata(bag_dir: Path, meta: BagMetadata) -> None:
    """Write metadata.yaml atomically (temp file + rename): a reader never sees half a file."""
    target = bag_dir / METADATA_FILE
    tmp = bag_dir / (METADATA_FILE + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(dump_metadata(meta))
            fh.flush()
        os.replace(tmp, target)
    except OSError as err:
        raise BagWriteError(f"cannot write {target}: {err.strerror or err}") from err


def read_metadata(bag_dir: Path) -> BagMetadata:
    """Parse metadata.yaml; BagError naming the file and the problem when it is unusable."""
    path = bag_dir / METADATA_FILE
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise BagError(f"cannot read {path}: {err.strerror or err}") from err
    except yaml.YAMLError as err:
        raise BagError(f"{path} is not valid YAML ({_one_line(err)})") from err
    except UnicodeDecodeError as err:
        raise BagError(f"{path} is not text ({err.reason} at byte {err.start})") from err
    if not isinstance(data, dict) or not isinstance(data.get("rosbag2_bagfile_information"),
                                                    dict):
        raise BagError(f"{path} is not rosbag2 metadata (no rosbag2_bagfile_information "
                       "mapping)")
    try:
        info = data["rosbag2_bagfile_information"]
        storage = info.get("storage_identifier", "")
        if storage != "mcap":
            raise BagError(f"{path}: storage {storage!r} is not supported (only mcap bags)")
        topics = []
        for entry in info.get("topics_with_message_count") or []:
            tm = entry["topic_metadata"]
            qos_raw = tm.get("offered_qos_profiles") or []
            if isinstance(qos_raw, str):  # metadata v8 and older: a YAML string
                qos_raw = yaml.safe_load(qos_raw) or []
            topics.append(TopicRecord(
                name=tm["name"], msgtype=tm["type"], rihs01=tm.get("type_description_hash", ""),
                qos=tuple(QosProfile.from_metadata(q) for q in qos_raw),
                count=int(entry.get("message_count", 0)),
            ))
        start = int(info.get("starting_time", {}).get("nanoseconds_since_epoch", 0))
        duration = int(info.get("duration", {}).get("nanoseconds", 0))
        files = tuple(info.get("relative_file_paths") or ())
        return BagMetadata(
            files=files, topics=tuple(topics), start_ns=start, end_ns=start + duration,
            compression=str(info.get("compression_format") or ""),
            custom_data={str(k): str(v) for k, v in (info.get("custom_data") or {}).items()},
            ros_distro=str(info.get("ros_distro") or ""),
        )
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise BagError(f"{path} is not rosbag2 metadata ({type(err).__name__}: {err})") from err


def _one_line(err: yaml.YAMLError) -> str:
    """A YAML error as one line: the problem and where (PyYAML's message spans lines)."""
    mark = getattr(err, "problem_mark", None)
    problem = getattr(err, "problem", None) or str(err)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return " ".join(f"{problem}{where}".split())


def encode_run_info(run_info: Mapping[str, Any] | str) -> str:
    """Run info as a JSON object string; BagError if it is not a JSON object."""
    if isinstance(run_info, str):
        try:
            value = json.loads(run_info) if run_info.strip() else {}
        except json.JSONDecodeError as err:
            raise BagError(f"run_info is not valid JSON ({err}): {run_info!r}") from err
    else:
        value = dict(run_info)
    if not isinstance(value, dict):
        raise BagError(f"run_info must be a JSON object, got {run_info!r}")
    try:
        return json.dumps(value, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise BagError(f"run_info cannot be stored as JSON: {err}") from err


def decode_run_info(custom_data: Mapping[str, str]) -> dict[str, Any]:
    text = custom_data.get(RUN_INFO_KEY)
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        return {"unparsed": text}
    return value if isinstance(value, dict) else {"value": value}


def topics_by_name(topics: Sequence[TopicRecord]) -> dict[str, TopicRecord]:
    return {t.name: t for t in topics}
