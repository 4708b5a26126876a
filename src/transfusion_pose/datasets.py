"""Multi-view data sets for training and evaluation, behind one interface.

A data set has `len()` view pairs and `views(i)`: the two view dicts that
train_data.make_example takes (image: the network crop, camera: CameraModel, crop: Crop,
joints_image: union-20 joints in original pixels, visible, joint_weight), so crops, GPE rays and
targets of every source come from the code path the synthetic sampler uses.

H36MToolboxPairs  Human3.6M as H36M-Toolbox prepares it for the official code: ROOT/h36m/annot/
                  h36m_{train,validation}.pkl (a list of per-view records: image, joints_2d
                  (17,2) px, joints_3d_camera (17,3) mm in the camera frame (joints_3d is
                  the camera frame too, with H36M's universal skeleton), joints_vis (17,3),
                  center, scale (side / 200), camera {R, T (centre, mm), fx, fy, cx, cy, k, p},
                  subject, action, subaction, image_id, camera_id 0-3) and
                  ROOT/h36m/images/<image>.
                  Complete 4-view groups only, the damaged S9 sequences dropped, every 5th
                  group in training and every 64th in test, as the official get_group.
OfflinePairs      the project's offline layout (synth/dataset.py, offline_pipeline): a folder
                  rig.yaml + <camera>/<frame id>.{png,jpg} + gt.json, or a folder of such
                  folders; crops from the ground-truth root box (offline_pipeline --crop gt).
h36m_to_offline   writes H36M groups in the offline layout (one folder per subject, images
                  linked) so evaluation runs through the C++ offline_pipeline.

parse_with_protocol reads a protocol YAML (config/protocols/) for train.py and evaluate.py.
"""
import json
import os
import pickle

import cv2
import numpy as np
import yaml

from transfusion_pose.camera_model import CameraModel
from transfusion_pose.crop import PIXELS_PER_SCALE_UNIT, Crop
from transfusion_pose.rig import rig_from_models, save_rig
from transfusion_pose.skeleton import JOINTS, UNION_JOINTS, UNION_TO_H36M

DATASETS = ("synth", "h36m", "offline")
REPO = os.path.abspath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
DEFAULT_PROTOCOLS = {"h36m": os.path.join(REPO, "config", "protocols", "h36m_paper.yaml")}

H36M_CAMERAS = ("cam1", "cam2", "cam3", "cam4")  # camera_id 0..3
OFFICIAL_PAIRS = (("cam1", "cam3"), ("cam2", "cam4"))
TRAIN_EVERY, TEST_EVERY = 5, 64
# S9 sequences with broken ground truth, dropped by the official code: (action, subaction) of
# Greeting-2, SittingDown-2, Waiting-1.
DAMAGED_S9 = frozenset({(5, 2), (10, 2), (13, 1)})
# The official loader keeps the first 1000 rows (two H36M cameras are 1000 x 1002).
H36M_IMAGE_ROWS = 1000
SPLITS = ("train", "validation")


# ---------------------------------------------------------------------------------------------
# Joints: the 17 of a data set -> the network's 20 union channels (official do_mapping)


def to_union(joints_17, fill=0.0):
    """(17, k) H36M joints -> (20, k) union channels; the 3 channels H36M lacks get `fill`."""
    joints_17 = np.asarray(joints_17)
    out = np.full((len(UNION_JOINTS),) + joints_17.shape[1:], fill, dtype=joints_17.dtype)
    out[UNION_TO_H36M] = joints_17
    return out


def read_image(path, rows=None):
    image = cv2.imread(path, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if image is None:
        raise ValueError(f"image {path}: missing or unreadable")
    return image[:rows] if rows else image


# ---------------------------------------------------------------------------------------------
# Human3.6M (H36M-Toolbox records)


def _scalar(value):
    return float(np.asarray(value, dtype=np.float64).reshape(-1)[0])


def h36m_camera(cam, name, width, height):
    """CameraModel (metres) of an H36M-Toolbox camera dict: X_cam = R (X_world - T), T in mm;
    distortion (k0, k1, k2, p0, p1) is OpenCV plumb_bob (k0, k1, p0, p1, k2)."""
    try:
        R = np.asarray(cam["R"], dtype=np.float64).reshape(3, 3)
        T = np.asarray(cam["T"], dtype=np.float64).reshape(3)
        fx, fy, cx, cy = (_scalar(cam[k]) for k in ("fx", "fy", "cx", "cy"))
        k = np.asarray(cam["k"], dtype=np.float64).reshape(3)
        p = np.asarray(cam["p"], dtype=np.float64).reshape(2)
    except KeyError as exc:
        raise ValueError(f"camera {name}: the record's camera lacks {exc}") from None
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    D = np.array([k[0], k[1], p[0], p[1], k[2]])
    return CameraModel(width, height, K, D, "plumb_bob", R, T / 1000.0, name)


def h36m_annotation(root, split):
    """(records, image folder) of an H36M-Toolbox split under root (root/h36m/annot or
    root/annot)."""
    if split not in SPLITS:
        raise ValueError(f"split: expected one of {SPLITS}, got {split!r}")
    for base in (os.path.join(root, "h36m"), root):
        path = os.path.join(base, "annot", f"h36m_{split}.pkl")
        if os.path.isfile(path):
            with open(path, "rb") as f:
                records = pickle.load(f)
            if not isinstance(records, list):
                raise ValueError(f"{path}: expected a list of per-view records")
            return records, os.path.join(base, "images")
    raise ValueError(f"--root: no annot/h36m_{split}.pkl under {root} or {root}/h36m "
                     "(H36M-Toolbox layout)")


def h36m_world_joints(record):
    """(17,3) world joints in metres of a record: its camera-frame joints_3d_camera taken to the
    world, X_world = R^T X_cam + T, as the official 3-D evaluation does."""
    if "joints_3d_camera" not in record:
        raise ValueError(f"record {record.get('image', '?')}: lacks joints_3d_camera (H36M-Toolbox "
                         "writes it; its joints_3d are camera coordinates of a universal skeleton)")
    cam = record["camera"]
    R = np.asarray(cam["R"], np.float64).reshape(3, 3)
    T = np.asarray(cam["T"], np.float64).reshape(3)
    return (np.asarray(record["joints_3d_camera"], np.float64).reshape(-1, 3) @ R + T) / 1000.0


def is_damaged(record):
    return int(record["subject"]) == 9 and \
        (int(record["action"]), int(record["subaction"])) in DAMAGED_S9


def h36m_groups(records, subjects, every):
    """Indices [cam1, cam2, cam3, cam4] of the complete 4-view groups (same subject, action,
    subaction, image_id) of `subjects`, damaged S9 sequences dropped, every `every`-th kept,
    in the records' order (official get_group)."""
    subjects = {int(s) for s in subjects}
    groups = {}
    for i, r in enumerate(records):
        if int(r["subject"]) not in subjects or is_damaged(r):
            continue
        key = (int(r["subject"]), int(r["action"]), int(r["subaction"]), int(r["image_id"]))
        cam = int(r["camera_id"])
        if not 0 <= cam < len(H36M_CAMERAS):
            raise ValueError(f"record {i}: camera_id {cam} outside 0..3")
        groups.setdefault(key, [-1] * len(H36M_CAMERAS))[cam] = i
    complete = [g for g in groups.values() if min(g) >= 0]
    return complete[::int(every)]


class H36MToolboxPairs:
    """View pairs of Human3.6M groups (see the module doc). Crop = (center, scale * 200) of the
    record, target weight = joints_vis (official); no augmentation."""

    def __init__(self, root, split, subjects, pairs=OFFICIAL_PAIRS, image_size=256, every=None):
        self.root, self.split, self.image_size = root, split, int(image_size)
        self.records, self.image_dir = h36m_annotation(root, split)
        every = (TRAIN_EVERY if split == "train" else TEST_EVERY) if every is None else every
        self.groups = h36m_groups(self.records, subjects, every)
        try:
            self.pairs = [(H36M_CAMERAS.index(a), H36M_CAMERAS.index(b)) for a, b in pairs]
        except ValueError:
            raise ValueError(f"pairs: expected names of {H36M_CAMERAS}, got {pairs}") from None
        self._image_sizes = {}

    def __len__(self):
        return len(self.groups) * len(self.pairs)

    def __repr__(self):
        return f"H36MToolboxPairs({self.root!r}, {self.split!r}: {len(self.groups)} groups)"

    def image_path(self, record):
        return os.path.join(self.image_dir, record["image"])

    def camera(self, record, image=None):
        """The record's CameraModel; its size is the image's (first H36M_IMAGE_ROWS rows)."""
        key = (int(record["subject"]), int(record["camera_id"]))
        if image is not None:
            self._image_sizes[key] = image.shape[1], image.shape[0]
        elif key not in self._image_sizes:
            self._image_sizes[key] = read_image(self.image_path(record), H36M_IMAGE_ROWS).shape[1::-1]
        width, height = self._image_sizes[key]
        return h36m_camera(record["camera"], H36M_CAMERAS[int(record["camera_id"])], width, height)

    def view(self, index):
        """The view dict of record `index` (make_example's input)."""
        r = self.records[index]
        image = read_image(self.image_path(r), H36M_IMAGE_ROWS)
        camera = self.camera(r, image)
        crop = Crop(np.asarray(r["center"], np.float64).reshape(2),
                    _scalar(r["scale"]) * PIXELS_PER_SCALE_UNIT, self.image_size)
        vis = to_union(np.asarray(r["joints_vis"], np.float64).reshape(len(JOINTS), -1)[:, 0])
        return {"image": crop.warp(image), "camera": camera, "crop": crop,
                "joints_image": to_union(np.asarray(r["joints_2d"], np.float64).reshape(-1, 2)),
                "visible": vis > 0, "joint_weight": vis.astype(np.float32)}

    def views(self, i):
        group, pair = divmod(int(i), len(self.pairs))
        return [self.view(self.groups[group][c]) for c in self.pairs[pair]]


# ---------------------------------------------------------------------------------------------
# The offline layout (rig.yaml + frames + gt.json)


def offline_folders(root):
    """root itself when it holds gt.json, else its sub-folders that do (sorted)."""
    if os.path.isfile(os.path.join(root, "gt.json")):
        return [root]
    found = sorted(os.path.join(root, d) for d in os.listdir(root) if os.path.isdir(os.path.join(root, d))
                   and os.path.isfile(os.path.join(root, d, "gt.json"))) if os.path.isdir(root) else []
    if not found:
        raise ValueError(f"--root: {root} holds no gt.json, nor do its sub-folders "
                         "(offline layout: rig.yaml, <camera>/<frame>.png, gt.json)")
    return found


def frame_image_path(folder, camera, fid):
    for ext in (".png", ".jpg"):
        path = os.path.join(folder, camera, fid + ext)
        if os.path.exists(path):
            return path
    return None


class OfflinePairs:
    """View pairs of offline folders: every frame with ground truth x every rig pair (or
    `pairs`) whose two images exist. Crops from the ground-truth root (offline_pipeline --crop
    gt); gt.json's `visible` (occlusion) does not weight the target, as for synthetic data."""

    def __init__(self, root, image_size, pairs=None):
        from transfusion_pose.synth.dataset import read_dataset
        self.root, self.image_size = root, int(image_size)
        self.sets = [read_dataset(folder) for folder in offline_folders(root)]
        self.items = []
        for k, ds in enumerate(self.sets):
            names = ds.rig.names()
            for a, b in (pairs or ds.rig.pairs):
                if a not in names or b not in names:
                    raise ValueError(f"pairs: {a}-{b} is not a pair of cameras of {ds.root}/rig.yaml")
            for f, frame in enumerate(ds.frames):
                for a, b in (pairs or ds.rig.pairs):
                    if all(c in frame["views"] and frame_image_path(ds.root, c, frame["id"])
                           for c in (a, b)):
                        self.items.append((k, f, a, b))

    def __len__(self):
        return len(self.items)

    def __repr__(self):
        return f"OfflinePairs({self.root!r}: {len(self.sets)} folders)"

    def view(self, ds, frame, name):
        camera = ds.rig.camera(name).model
        crop = Crop.from_root(camera, frame["joints_3d"][0], self.image_size)
        truth = frame["views"][name]
        image = read_image(frame_image_path(ds.root, name, frame["id"]))
        return {"image": crop.warp(image), "camera": camera, "crop": crop,
                "joints_image": to_union(truth["joints_2d"]),
                "visible": to_union(truth["visible"], fill=False),
                "joint_weight": to_union(np.ones(len(JOINTS), np.float32))}

    def views(self, i):
        k, f, a, b = self.items[int(i)]
        ds = self.sets[k]
        return [self.view(ds, ds.frames[f], a), self.view(ds, ds.frames[f], b)]


def h36m_to_offline(pairs_set, out_dir, progress=True):
    """Write the groups of an H36MToolboxPairs in the offline layout, one folder per subject
    (out_dir/S<n>: rig.yaml of that subject's cameras with the set's pairs, <camera>/<frame id>
    linking the H36M image, gt.json with the world joints in metres (h36m_world_joints) and
    joints_vis as `visible`).
    Frame ids are <action>_<subaction>_<image_id>. Returns the folders written."""
    from tqdm import tqdm
    by_subject = {}
    for g in pairs_set.groups:
        by_subject.setdefault(int(pairs_set.records[g[0]]["subject"]), []).append(g)
    pair_names = [[H36M_CAMERAS[a], H36M_CAMERAS[b]] for a, b in pairs_set.pairs]
    folders = []
    for subject, groups in sorted(by_subject.items()):
        folder = os.path.join(out_dir, f"S{subject}")
        # offline_pipeline reads whole images and checks their size against the rig: the
        # cameras get the files' sizes (1000 x 1002 for two H36M cameras; the official loader's
        # 1000-row cut only blackens the crop below row 1000)
        models = []
        for i in groups[0]:
            r = pairs_set.records[i]
            h, w = read_image(pairs_set.image_path(r)).shape[:2]
            models.append(h36m_camera(r["camera"], H36M_CAMERAS[int(r["camera_id"])], w, h))
        for m in models:
            os.makedirs(os.path.join(folder, m.name), exist_ok=True)
        save_rig(rig_from_models(models, pair_names), os.path.join(folder, "rig.yaml"))
        frames = []
        for g in tqdm(groups, desc=f"S{subject} -> offline", unit="frame", disable=not progress):
            first = pairs_set.records[g[0]]
            fid = f"{int(first['action']):02d}_{int(first['subaction']):02d}_{int(first['image_id']):06d}"
            views = {}
            for cam, i in zip(H36M_CAMERAS, g):
                r = pairs_set.records[i]
                src = os.path.abspath(pairs_set.image_path(r))
                link = os.path.join(folder, cam, fid + os.path.splitext(src)[1])
                if os.path.lexists(link):
                    os.remove(link)
                os.symlink(src, link)
                views[cam] = {"joints_2d": np.asarray(r["joints_2d"], np.float64).reshape(-1, 2).tolist(),
                              "visible": [bool(v > 0) for v in
                                          np.asarray(r["joints_vis"]).reshape(len(JOINTS), -1)[:, 0]]}
            frames.append({"id": fid, "stamp": float(len(frames)),
                           "joints_3d": h36m_world_joints(first).tolist(),
                           "views": views})
        with open(os.path.join(folder, "gt.json"), "w") as f:
            json.dump({"world_frame": "world", "joint_names": list(JOINTS), "frames": frames}, f)
        folders.append(folder)
    return folders


# ---------------------------------------------------------------------------------------------
# Protocols (config/protocols/*.yaml)


PROTOCOL_KEYS = {"dataset", "train_subjects", "test_subjects", "train_every", "test_every", "pairs",
                 "image_size", "augmentation", "optimizer", "lr", "epochs", "lr_decay_epochs",
                 "lr_factor", "warmup_steps", "variant", "view_rule"}
# Protocol key -> the CLI option (argparse dest) whose default it sets.
PROTOCOL_FLAGS = {"dataset": "dataset", "image_size": "image_size", "lr": "lr", "epochs": "epochs",
                  "lr_decay_epochs": "lr_decay_epochs", "warmup_steps": "warmup_steps",
                  "variant": "variant", "view_rule": "view_rule"}


def load_protocol(path):
    """The protocol dict; ValueError naming what it asks for that is not implemented."""
    try:
        with open(path) as f:
            protocol = yaml.safe_load(f)
    except OSError as exc:
        raise ValueError(f"--protocol: cannot read {path} ({exc.strerror})") from None
    if not isinstance(protocol, dict):
        raise ValueError(f"--protocol: {path} is not a mapping")
    unknown = sorted(set(protocol) - PROTOCOL_KEYS)
    if unknown:
        raise ValueError(f"--protocol: {path}: unknown keys {unknown} (known: {sorted(PROTOCOL_KEYS)})")
    for key, value in (protocol.get("augmentation") or {}).items():
        if key not in ("scale_factor", "rotation_factor", "flip"):
            raise ValueError(f"--protocol: {path}: augmentation.{key} is not implemented")
        if value:
            raise ValueError(f"--protocol: {path}: augmentation.{key} = {value} is not implemented "
                             "(real data sets train without augmentation, as the official protocol)")
    if str(protocol.get("optimizer", "adam")).lower() != "adam":
        raise ValueError(f"--protocol: {path}: optimizer {protocol['optimizer']!r} is not "
                         "implemented (adam only)")
    if float(protocol.get("lr_factor", 0.1)) != 0.1:
        raise ValueError(f"--protocol: {path}: lr_factor {protocol['lr_factor']} is not "
                         "implemented (x0.1 decays only)")
    if protocol.get("dataset", "h36m") not in DATASETS:
        raise ValueError(f"--protocol: {path}: dataset {protocol['dataset']!r} not in {DATASETS}")
    return protocol


def parse_with_protocol(parser, argv=None):
    """parser.parse_args(argv) with a protocol's values as defaults (--protocol, or the default
    protocol of --dataset): explicit flags win. -> (args, protocol dict or None)."""
    args = parser.parse_args(argv)
    path = getattr(args, "protocol", None) or DEFAULT_PROTOCOLS.get(getattr(args, "dataset", None))
    if not path:
        return args, None
    protocol = load_protocol(path)
    dests = {a.dest for a in parser._actions}
    parser.set_defaults(**{dest: protocol[key] for key, dest in PROTOCOL_FLAGS.items()
                           if key in protocol and dest in dests})
    args = parser.parse_args(argv)
    args.protocol = path
    if protocol.get("dataset") and getattr(args, "dataset", protocol["dataset"]) != protocol["dataset"]:
        raise ValueError(f"--protocol: {path} is a {protocol['dataset']} protocol, not for "
                         f"--dataset {args.dataset}")
    return args, protocol


def h36m_pairs(args, protocol, split):
    """H36MToolboxPairs of a protocol's training or test subjects."""
    protocol = protocol or load_protocol(DEFAULT_PROTOCOLS["h36m"])
    train = split == "train"
    return H36MToolboxPairs(args.root, split,
                            protocol["train_subjects" if train else "test_subjects"],
                            protocol.get("pairs", OFFICIAL_PAIRS),
                            getattr(args, "image_size", protocol.get("image_size", 256)),
                            protocol.get("train_every" if train else "test_every"))


def training_sets(args, protocol):
    """(training set, validation set or None) of train.py's --dataset h36m / offline (no
    validation set is loaded with --val-every 0)."""
    validate = getattr(args, "val_every", 1) > 0
    if args.dataset == "h36m":
        return (h36m_pairs(args, protocol, "train"),
                h36m_pairs(args, protocol, "validation") if validate else None)
    if args.dataset == "offline":
        pairs = (protocol or {}).get("pairs")
        val = OfflinePairs(args.val_root, args.image_size, pairs) if args.val_root and validate else None
        return OfflinePairs(args.root, args.image_size, pairs), val
    raise ValueError(f"--dataset: {args.dataset!r} is not a finite data set")
