"""Which reader opens a path, decided by what the path is."""

from __future__ import annotations

from pathlib import Path

from replay.readers import Reader
from replay.readers.folder import ImageFolder, image_files, kitti_ground_truth, kitti_sequences
from replay.readers.mcap_file import MAGIC, McapFile
from tracking.errors import DriveError, Warnings

ROS1_MAGIC = b"#ROSBAG V2.0"
# What `vegetrack simulate OUTDIR` writes, in the order an OUTDIR is searched.
_OUTDIR_ENTRIES = ("drive.mcap", "drive", "drive.bag", "images")


def _magic(path: Path) -> bytes:
    try:
        with open(path, "rb") as fh:
            return fh.read(13)
    except OSError as e:
        raise DriveError(f"{path}: cannot read: {e.strerror}") from e


def _file(path: Path, warnings: Warnings) -> Reader:
    head = _magic(path)
    if not head:
        raise DriveError(f"{path}: empty file (0 bytes)")
    if head.startswith(MAGIC[:8]) or path.suffix == ".mcap":
        return McapFile(path, warnings)
    if head.startswith(ROS1_MAGIC) or path.suffix == ".bag":
        from replay.readers.rosbag import Ros1Bags

        return Ros1Bags([path], warnings)
    if path.suffix == ".db3" or path.name == "metadata.yaml":
        from replay.readers.rosbag import Ros2BagFolder

        return Ros2BagFolder(path.parent, warnings)
    raise DriveError(f"{path}: unsupported file (not MCAP, ROS 1 bag or ROS 2 bag storage)")


def find_reader(path: Path, warnings: Warnings) -> tuple[Reader, Path]:
    """The reader for ``path`` and the folder holding ``scene.json``/``gt.txt`` beside it.

    - a file: ``.mcap``, ``.bag`` (by magic bytes, else by suffix);
    - a ROS 2 bag folder (``metadata.yaml``); a folder of ``.bag`` files (one drive, split);
    - a folder of images; ``root/images/<seq>`` of a KITTI MOTS / LettuceMOTS root (format "kitti");
    - a ``vegetrack simulate`` OUTDIR (opens the one drive inside it).
    """
    if not path.exists():
        raise DriveError(f"{path}: no such file or folder")
    if path.is_file():
        return _file(path, warnings), path.parent
    if (path / "metadata.yaml").is_file():
        from replay.readers.rosbag import Ros2BagFolder

        return Ros2BagFolder(path, warnings), path.parent
    try:
        entries = sorted(path.iterdir())
    except OSError as e:
        raise DriveError(f"{path}: cannot list: {e.strerror}") from e
    if image_files(path):
        kitti = kitti_ground_truth(path) is not None
        return ImageFolder(path, warnings, "kitti" if kitti else "folder"), path.parent
    seqs = kitti_sequences(path) or (kitti_sequences(path.parent) if path.name == "images" else [])
    if len(seqs) == 1:
        return ImageFolder(seqs[0], warnings, "kitti"), seqs[0].parent
    if seqs:
        listed = ", ".join(str(s) for s in seqs[:8]) + (" ..." if len(seqs) > 8 else "")
        raise DriveError(f"{path}: a KITTI MOTS root with {len(seqs)} sequences; open one: {listed}")
    bags = [p for p in entries if p.suffix == ".bag" and p.is_file()]
    inside = [path / n for n in _OUTDIR_ENTRIES if (path / n).exists()]
    if len(inside) == 1:
        return find_reader(inside[0], warnings)[0], path
    if len(inside) > 1:
        raise DriveError(f"{path}: holds several drives ({', '.join(p.name for p in inside)}); open one of them")
    if bags:
        from replay.readers.rosbag import Ros1Bags

        return Ros1Bags(bags, warnings), path
    mcaps = [p for p in entries if p.suffix == ".mcap" and p.is_file()]
    if len(mcaps) == 1:
        return McapFile(mcaps[0], warnings), path
    raise DriveError(f"{path}: no drive here (no .mcap, metadata.yaml, .bag or .jpg/.png images)")
