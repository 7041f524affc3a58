"""Open a robot log, whatever it was recorded as, behind one interface (`LogReader`).

- `.mcap`: ROS 2 MCAP, decoded from the schemas stored in the file (mcap + mcap-ros2-support);
- a rosbag2 folder (metadata.yaml with one `.mcap`, or `.db3` files);
- a bare sqlite3 `.db3` (rosbag2 storage without metadata.yaml), decoded with the ROS 2 Humble types;
- a ROS 1 `.bag`, decoded from the msgdefs it carries (rosbags).

Usage::

    with open_log("drive.mcap") as reader:
        scan_topic = reader.find_topic("sensor_msgs/msg/LaserScan")
        for message in reader.messages([scan_topic], start=10.0):
            ...
"""

from __future__ import annotations

from pathlib import Path

from prism_loc.errors import UserError
from prism_loc.io.log_base import LogIndex, LogMessage, LogReader, TopicInfo
from prism_loc.yaml_safe import load_yaml_file, regular_file

__all__ = ["LogIndex", "LogMessage", "LogReader", "TopicInfo", "log_files", "open_log"]


def _bag_metadata(folder: Path) -> tuple[Path, dict, list[str]]:
    """(metadata.yaml, its rosbag2_bagfile_information, relative_file_paths) of a rosbag2 folder, checked."""
    metadata_path = folder / "metadata.yaml"
    if not metadata_path.is_file():
        raise UserError(f"{folder}: a folder log must be a rosbag2 folder with a metadata.yaml (none found)")
    document = load_yaml_file(metadata_path, "rosbag2 metadata")  # size, depth and alias limits, UTF-8 checked
    try:
        info = document["rosbag2_bagfile_information"]
        info.get("storage_identifier", "")
        files = info.get("relative_file_paths", [])
    except (KeyError, TypeError, AttributeError) as exc:
        raise UserError(f"{metadata_path}: not rosbag2 metadata (expected rosbag2_bagfile_information)") from exc
    if not isinstance(files, list) or not all(isinstance(name, str) for name in files):
        raise UserError(f"{metadata_path}: relative_file_paths must be a list of file names, not {files!r:.80}")
    return metadata_path, info, files


def log_files(path: str | Path) -> list[Path]:
    """The files that reading the log at `path` opens: the file itself, or a rosbag2 folder's metadata.yaml and
    the files it lists (relative to the folder as written, `..` included: a caller confining reads to some
    folders resolves and checks them, `app/studio/data_roots.py`)."""
    p = Path(path)
    if p.is_dir() or p.name == "metadata.yaml":
        folder = p if p.is_dir() else p.parent
        metadata_path, _, files = _bag_metadata(folder)
        return [metadata_path, *(folder / name for name in files)]
    return [p]


def _rosbag2_folder(folder: Path) -> LogReader:
    metadata_path, info, files = _bag_metadata(folder)
    storage = info.get("storage_identifier", "")
    missing = [name for name in files if not (folder / name).is_file()]
    if missing:
        raise UserError(f"{metadata_path}: lists {', '.join(missing)}, not found in {folder}")
    if info.get("compression_mode"):
        raise UserError(f"{metadata_path}: compressed rosbag2 bags ({info['compression_mode']}) are not supported")
    if storage == "mcap" and len(files) == 1:
        # One MCAP file holds its own summary and schemas: read it directly, with seeking.
        from prism_loc.io.mcap_source import McapLogReader

        return McapLogReader(str(folder / files[0]), format="rosbag2-mcap")
    if storage in ("sqlite3", "mcap"):
        from prism_loc.io.rosbags_source import RosbagsLogReader

        return RosbagsLogReader(str(folder), format=f"rosbag2-{storage}")
    raise UserError(f"{metadata_path}: storage_identifier {storage!r}, expected sqlite3 or mcap")


def open_log(path: str | Path) -> LogReader:
    """A reader for the log at `path`; UserError naming the file when it is missing or not a log."""
    p = Path(path)
    if not p.exists():
        raise UserError(f"{p}: no such log file or folder")
    if p.is_dir():
        return _rosbag2_folder(p)
    regular_file(p, "log")  # a FIFO named x.mcap would block the reader forever, a device never end
    suffix = p.suffix.lower()
    if suffix == ".mcap":
        from prism_loc.io.mcap_source import McapLogReader

        return McapLogReader(str(p))
    if suffix == ".db3":
        from prism_loc.io.rosbags_source import RosbagsLogReader

        return RosbagsLogReader(str(p), format="sqlite3")
    if suffix == ".bag":
        from prism_loc.io.rosbags_source import RosbagsLogReader

        return RosbagsLogReader(str(p), format="ros1-bag")
    if p.name == "metadata.yaml":
        return _rosbag2_folder(p.parent)
    raise UserError(
        f"{p}: unknown log format {suffix or '(no extension)'}, expected .mcap, .db3, .bag or a rosbag2 folder"
    )
