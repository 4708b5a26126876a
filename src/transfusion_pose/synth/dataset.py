"""Offline multi-view dataset folders, the layout the C++ offline runner reads and writes:

    DIR/rig.yaml                    the rig (rig.save_rig, intrinsics inline)
    DIR/<camera name>/<frame id>.png
    DIR/gt.json                     {"world_frame": "world", "joint_names": [17 H36M names],
                                     "frames": [{"id": "000000", "stamp": t,
                                                 "joints_3d": [[x, y, z]] * 17,   (metres)
                                                 "views": {"cam1": {"joints_2d": [[u, v]] * 17,
                                                                    "visible": [bool] * 17}}}]}

joints_2d are distorted pixels of the original images; a camera missing from a frame's views
has no image for that frame.
"""
import json
import os
from dataclasses import dataclass

import cv2
import numpy as np

from ..rig import load_rig, save_rig
from ..skeleton import JOINTS, UNION_TO_H36M


def frame_id(index):
    return f"{int(index):06d}"


class DatasetWriter:
    """Writes a dataset folder frame by frame; gt.json is written by close() (or on exit of a
    ``with`` block)."""

    def __init__(self, out_dir, rig):
        self.out_dir = str(out_dir)
        self.rig = rig
        os.makedirs(self.out_dir, exist_ok=True)
        for cam in rig.cameras:
            os.makedirs(os.path.join(self.out_dir, cam.name), exist_ok=True)
        save_rig(rig, os.path.join(self.out_dir, "rig.yaml"), inline_intrinsics=True)
        self.frames = []

    def add(self, index, stamp, frame):
        """Add a FrameRenderer.render result (union-20 joints; stored as the 17 H36M joints)."""
        fid = frame_id(index)
        views = {}
        for name, view in frame["views"].items():
            if "image" in view:
                path = os.path.join(self.out_dir, name, fid + ".png")
                if not cv2.imwrite(path, view["image"]):
                    raise ValueError(f"DatasetWriter: cannot write {path}")
            views[name] = {
                "joints_2d": np.asarray(view["joints_2d"])[UNION_TO_H36M].round(4).tolist(),
                "visible": [bool(v) for v in np.asarray(view["visible"])[UNION_TO_H36M]],
            }
        joints = np.asarray(frame["joints_3d"])
        if joints.shape[0] == 20:
            joints = joints[UNION_TO_H36M]
        self.frames.append({"id": fid, "stamp": float(stamp),
                            "joints_3d": joints.round(6).tolist(), "views": views})
        return fid

    def add_images_only(self, index, frame):
        """Write a frame's images without ground truth (a frame without the person)."""
        fid = frame_id(index)
        for name, view in frame["views"].items():
            path = os.path.join(self.out_dir, name, fid + ".png")
            if not cv2.imwrite(path, view["image"]):
                raise ValueError(f"DatasetWriter: cannot write {path}")
        return fid

    def close(self):
        doc = {"world_frame": self.rig.world_frame, "joint_names": list(JOINTS),
               "frames": self.frames}
        with open(os.path.join(self.out_dir, "gt.json"), "w") as f:
            json.dump(doc, f)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class Dataset:
    root: str
    rig: object
    world_frame: str
    joint_names: list
    frames: list   # dicts as in gt.json, with numpy arrays

    def image(self, camera, fid):
        """BGR image of ``camera`` at frame id ``fid``; ValueError if it is missing."""
        path = os.path.join(self.root, camera, f"{fid}.png")
        img = cv2.imread(path, cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"Dataset: no image {path}")
        return img


def read_dataset(root):
    """Load a dataset folder (rig, ground truth; images on demand)."""
    root = str(root)
    gt_path = os.path.join(root, "gt.json")
    try:
        with open(gt_path) as f:
            doc = json.load(f)
    except OSError as e:
        raise ValueError(f"{gt_path}: cannot read ({e.strerror})") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{gt_path}: invalid JSON ({e})") from None
    for key in ("world_frame", "joint_names", "frames"):
        if key not in doc:
            raise ValueError(f"{gt_path}, key {key!r}: missing")
    n = len(doc["joint_names"])
    frames = []
    for fr in doc["frames"]:
        for key in ("id", "stamp", "joints_3d", "views"):
            if key not in fr:
                raise ValueError(f"{gt_path}, frame {fr.get('id', '?')}, key {key!r}: missing")
        j3 = np.asarray(fr["joints_3d"], dtype=np.float64)
        if j3.shape != (n, 3):
            raise ValueError(f"{gt_path}, frame {fr['id']}, key 'joints_3d': expected ({n}, 3), "
                             f"got {j3.shape}")
        views = {name: {"joints_2d": np.asarray(v["joints_2d"], dtype=np.float64),
                        "visible": np.asarray(v["visible"], dtype=bool)}
                 for name, v in fr["views"].items()}
        frames.append({"id": fr["id"], "stamp": float(fr["stamp"]), "joints_3d": j3,
                       "views": views})
    return Dataset(root, load_rig(os.path.join(root, "rig.yaml")), doc["world_frame"],
                   list(doc["joint_names"]), frames)
