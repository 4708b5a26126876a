"""Camera rig files: which cameras, their ROS topics, calibration, world pose and fusion pairs.

Format (YAML), metres, poses of each camera's optical frame in ``world_frame``::

    world_frame: world
    cameras:
      - name: cam1
        image_topic: /cam1/image_raw
        camera_info_topic: /cam1/camera_info
        frame_id: cam1_optical_frame
        intrinsics: calib/cam1.yaml   # camera_calibration_parsers YAML relative to this file,
                                      # a camera_info_manager URL (file://, package://,
                                      # ${NAME}, ${ROS_HOME}), or the same keys inline
        pose: {translation: [x, y, z], rotation: [qx, qy, qz, qw]}
    pairs: [[cam1, cam3], [cam2, cam4]]

Every problem is reported as a ValueError naming the file, the camera and the key.
"""
import os
import re
from dataclasses import dataclass, field

import numpy as np
import yaml

from .camera_model import CameraModel, DISTORTION_SIZES

# Plausibility bounds, the same as RigLimits in rig.h (test/data/rigs/errors.yaml pins both):
# finite values beyond them are typos or unit errors (mm for m).
MAX_IMAGE_SIDE = 32768       # px
MAX_FOCAL_PX = 1e6           # px
MAX_DISTORTION = 1e3         # |coefficient|
MAX_TRANSLATION_M = 1e4      # m from the world origin

CAMERA_KEYS = ("name", "image_topic", "camera_info_topic", "frame_id", "intrinsics", "pose")


@dataclass
class RigCamera:
    name: str
    image_topic: str
    camera_info_topic: str
    frame_id: str
    model: CameraModel


@dataclass
class Rig:
    world_frame: str = "world"
    cameras: list = field(default_factory=list)
    pairs: list = field(default_factory=list)

    def camera(self, name):
        """The RigCamera called ``name``; ValueError if there is none."""
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise ValueError(f"Rig: no camera named {name!r} (have {self.names()})")

    def names(self):
        return [cam.name for cam in self.cameras]

    def models(self):
        return [cam.model for cam in self.cameras]


def rig_from_models(models, pairs=(), world_frame="world"):
    """A Rig around CameraModels with the default topic/frame names /NAME/image_raw etc."""
    cams = [RigCamera(m.name, f"/{m.name}/image_raw", f"/{m.name}/camera_info",
                      f"{m.name}_optical_frame", m) for m in models]
    rig = Rig(world_frame, cams, [tuple(p) for p in pairs])
    _check_rig(rig, "<rig_from_models>")
    return rig


# --- loading ----------------------------------------------------------------------------------
class _Where:
    """Error-message context: file, camera, key."""

    def __init__(self, path, camera=None):
        self.path, self.camera = path, camera

    def error(self, key, message):
        cam = f", camera {self.camera!r}" if self.camera is not None else ""
        return ValueError(f"{self.path}{cam}, key {key!r}: {message}")


def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


def _require(mapping, key, where, kind=None):
    if not isinstance(mapping, dict) or key not in mapping:
        raise where.error(key, "missing")
    value = mapping[key]
    if kind is int and not _is_int(value):
        raise where.error(key, f"expected an integer, got {value!r}")
    if kind is not None and not isinstance(value, kind):
        raise where.error(key, f"expected {kind.__name__}, got {type(value).__name__}")
    return value


def _finite_list(value, n, where, key):
    try:
        arr = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise where.error(key, f"expected {n} numbers, got {value!r}") from None
    if arr.size != n:
        raise where.error(key, f"expected {n} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise where.error(key, f"non-finite value in {arr.tolist()}")
    return arr


def _matrix(mapping, key, rows, cols, where, cols_options=None):
    m = _require(mapping, key, where, dict)
    r, c, data = m.get("rows"), m.get("cols"), m.get("data")
    if not _is_int(r) or not _is_int(c) or data is None:
        raise where.error(key, "needs integer rows, cols and a data list")
    allowed_cols = cols_options if cols_options is not None else (cols,)
    if r != rows or c not in allowed_cols:
        raise where.error(key, f"expected a {rows}x{allowed_cols[0]} matrix, got {r}x{c}")
    return _finite_list(data, r * c, where, key + ".data").reshape(r, c)


def parse_intrinsics(data, where, name="cam"):
    """(width, height, K, D, model) from a camera_calibration_parsers mapping."""
    if not isinstance(data, dict):
        raise where.error("intrinsics", f"not a calibration mapping (camera_calibration_parsers "
                                        f"keys image_width, camera_matrix, ...), got "
                                        f"{type(data).__name__}")
    width = _require(data, "image_width", where, int)
    height = _require(data, "image_height", where, int)
    if width <= 0 or height <= 0:
        raise where.error("image_width", f"image size must be positive, got {width}x{height}")
    if width > MAX_IMAGE_SIDE or height > MAX_IMAGE_SIDE:
        raise where.error("image_width", f"implausible image size {width}x{height} (at most "
                                         f"{MAX_IMAGE_SIDE} px a side)")
    K = _matrix(data, "camera_matrix", 3, 3, where)
    fx, fy = K[0, 0], K[1, 1]
    if not (fx > 0 and fy > 0):
        raise where.error("camera_matrix", f"focal lengths must be positive, got fx={fx} fy={fy}")
    if fx > MAX_FOCAL_PX or fy > MAX_FOCAL_PX:
        raise where.error("camera_matrix", f"implausible focal length fx={fx:g} fy={fy:g} (at most "
                                           f"{MAX_FOCAL_PX:g} px)")
    if K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        raise where.error("camera_matrix", "last row must be [0, 0, 1]")
    if abs(K[0, 1]) > 1e-9:  # the crops, GPE rays and cv2.undistortPoints assume no skew
        raise where.error("camera_matrix", f"skew K[0][1] = {K[0, 1]:g} is not supported (must be 0)")
    model = _require(data, "distortion_model", where, str)
    if model not in DISTORTION_SIZES:
        raise where.error("distortion_model",
                          f"must be one of {sorted(DISTORTION_SIZES)}, got {model!r}")
    n = DISTORTION_SIZES[model]
    D = _matrix(data, "distortion_coefficients", 1, n, where).reshape(-1)
    for i, d in enumerate(D):
        if abs(d) > MAX_DISTORTION:
            raise where.error("distortion_coefficients", f"implausible distortion coefficient "
                                                         f"[{i}] = {d:g} (|d| at most "
                                                         f"{MAX_DISTORTION:g})")
    return width, height, K, D, model


def _load_yaml(path):
    try:
        with open(path) as f:
            return yaml.safe_load(f)
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: invalid YAML ({e})") from None


def load_intrinsics(path):
    """(width, height, K, D, model) from a camera_calibration_parsers YAML file."""
    data = _load_yaml(path)
    return parse_intrinsics(data, _Where(path))


def _package_name(folder):
    try:
        with open(os.path.join(folder, "package.xml")) as f:
            m = re.search(r"<name>\s*([^<\s]+)\s*</name>", f.read())
    except OSError:
        return ""
    return m.group(1) if m else ""


def _find_package(root, pkg, depth=3):
    """rospack's crawl, bounded: <root>/<pkg> first (Debian's /usr/share/<pkg>), then the tree
    below, not descending into packages, hidden or CATKIN_IGNOREd folders (as rig.cpp)."""
    if _package_name(root) == pkg:
        return root
    if _package_name(os.path.join(root, pkg)) == pkg:
        return os.path.join(root, pkg)
    if depth == 0 or any(os.path.exists(os.path.join(root, f))
                         for f in ("package.xml", "CATKIN_IGNORE")):
        return None
    try:
        entries = sorted(os.scandir(root), key=lambda e: e.name)
    except OSError:
        return None
    for e in entries:
        if e.is_dir() and not e.name.startswith("."):
            found = _find_package(e.path, pkg, depth - 1)
            if found:
                return found
    return None


def resolve_url(url, base_dir, camera_name=""):
    """A camera_info_manager URL or a plain path -> the file path (rig.cpp resolveCalibrationUrl):
    ${NAME} -> camera_name, ${ROS_HOME} -> $ROS_HOME (else ~/.ros), file:///abs/path,
    package://PKG/rest (PKG found on ROS_PACKAGE_PATH by its package.xml, no rospkg needed), a
    relative path against base_dir. ValueError for another scheme or an unknown package."""
    ros_home = os.environ.get("ROS_HOME") or os.path.join(os.path.expanduser("~"), ".ros")
    path = url.replace("${NAME}", camera_name).replace("${ROS_HOME}", ros_home)
    if path.startswith("file://"):
        return path[len("file://"):]
    if path.startswith("package://"):
        pkg, _, rest = path[len("package://"):].partition("/")
        env = os.environ.get("ROS_PACKAGE_PATH", "")
        for root in env.split(":"):
            found = _find_package(root, pkg) if root else None
            if found:
                return os.path.join(found, rest)
        raise ValueError(f"'{url}': package '{pkg}' not found on ROS_PACKAGE_PATH ('{env}')")
    if re.match(r"[A-Za-z][A-Za-z0-9+.-]*://", path):
        raise ValueError(f"'{url}': unsupported URL scheme (file:// and package:// are)")
    return path if os.path.isabs(path) else os.path.join(base_dir, path)


def load_rig(path):
    """Read and validate a rig file; returns a Rig."""
    path = str(path)
    data = _load_yaml(path)
    top = _Where(path)
    if not isinstance(data, dict):
        raise top.error("cameras", "the file must hold a mapping with world_frame, cameras, pairs")
    world_frame = _require(data, "world_frame", top, str)
    if not world_frame:
        raise top.error("world_frame", "must not be empty")
    cams_data = _require(data, "cameras", top, list)
    if not cams_data:
        raise top.error("cameras", "at least one camera is needed")
    base = os.path.dirname(os.path.abspath(path))
    cameras = []
    for i, cd in enumerate(cams_data):
        where = _Where(path, f"#{i}")
        if not isinstance(cd, dict):
            raise where.error("cameras", "each camera must be a mapping")
        name = _require(cd, "name", where, str)
        where = _Where(path, name)
        if any(c.name == name for c in cameras):
            raise where.error("name", "duplicate camera name")
        strings = {}
        for key in ("image_topic", "camera_info_topic", "frame_id"):
            strings[key] = _require(cd, key, where, str)
            if not strings[key]:
                raise where.error(key, "must not be empty")
        intr = _require(cd, "intrinsics", where)
        if isinstance(intr, str):
            try:
                ipath = resolve_url(intr, base, name)
            except ValueError as e:
                raise where.error("intrinsics", str(e)) from None
            try:
                idata = _load_yaml(ipath)
            except ValueError as e:
                raise where.error("intrinsics", str(e)) from None
            iwhere = _Where(f"{ipath} (intrinsics of {path})", name)
            width, height, K, D, model = parse_intrinsics(idata, iwhere, name)
        else:
            width, height, K, D, model = parse_intrinsics(intr, where, name)
        pose = _require(cd, "pose", where, dict)
        t = _finite_list(_require(pose, "translation", where), 3, where, "pose.translation")
        if np.linalg.norm(t) > MAX_TRANSLATION_M:
            raise where.error("pose.translation", f"implausible translation {t.tolist()} (at most "
                                                  f"{MAX_TRANSLATION_M:g} m from the origin: "
                                                  f"metres, not mm?)")
        q = _finite_list(_require(pose, "rotation", where), 4, where, "pose.rotation")
        qn = np.linalg.norm(q)
        if abs(qn - 1.0) > 1e-3:
            raise where.error("pose.rotation", f"quaternion [qx,qy,qz,qw] must be unit, norm {qn:g}")
        model_ = CameraModel.from_pose(width, height, K, D, model, t, q / qn, name)
        cameras.append(RigCamera(name, strings["image_topic"], strings["camera_info_topic"],
                                 strings["frame_id"], model_))
    pairs_data = _require(data, "pairs", top, list)
    pairs = []
    for p in pairs_data:
        if not isinstance(p, (list, tuple)) or len(p) != 2 or \
                not all(isinstance(n, str) for n in p):
            raise top.error("pairs", f"each pair must be two camera names, got {p!r}")
        pairs.append((p[0], p[1]))
    rig = Rig(world_frame, cameras, pairs)
    _check_rig(rig, path)
    return rig


def _check_rig(rig, path):
    names = rig.names()
    if len(set(names)) != len(names):
        raise ValueError(f"{path}, key 'cameras': duplicate camera names {names}")
    for a, b in rig.pairs:
        for n in (a, b):
            if n not in names:
                raise ValueError(f"{path}, camera {n!r}, key 'pairs': unknown camera "
                                 f"(have {names})")
        if a == b:
            raise ValueError(f"{path}, camera {a!r}, key 'pairs': a camera cannot pair with itself")
    seen = set()
    for a, b in rig.pairs:
        if frozenset((a, b)) in seen:
            raise ValueError(f"{path}, camera {a!r}, key 'pairs': duplicate pair [{a}, {b}]")
        seen.add(frozenset((a, b)))


# --- saving -----------------------------------------------------------------------------------
def intrinsics_dict(model):
    """camera_calibration_parsers mapping of a CameraModel (R = I, P = [K | 0])."""
    P = np.zeros((3, 4))
    P[:, :3] = model.K

    def mat(a):
        a = np.atleast_2d(a)
        return {"rows": int(a.shape[0]), "cols": int(a.shape[1]),
                "data": [float(v) for v in a.reshape(-1)]}

    return {"image_width": int(model.width), "image_height": int(model.height),
            "camera_name": model.name, "camera_matrix": mat(model.K),
            "distortion_model": model.distortion_model,
            "distortion_coefficients": mat(model.D.reshape(1, -1)),
            "rectification_matrix": mat(np.eye(3)), "projection_matrix": mat(P)}


class _FlowList(list):
    """A list YAML writes in [a, b, c] style."""


def _flow_list_representer(dumper, data):
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_FlowList, _flow_list_representer)


def _flowify(obj):
    if isinstance(obj, dict):
        return {k: _flowify(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        items = [_flowify(v) for v in obj]
        if all(isinstance(v, (int, float, str)) for v in items):
            return _FlowList(items)
        return items
    return obj


def save_intrinsics(model, path):
    """Write a camera_calibration_parsers YAML file for a CameraModel."""
    with open(path, "w") as f:
        yaml.dump(_flowify(intrinsics_dict(model)), f, Dumper=_Dumper, sort_keys=False)


def save_rig(rig, path, inline_intrinsics=True):
    """Write ``rig`` to ``path``. With inline_intrinsics=False each camera's calibration goes to
    calib/<name>.yaml next to the rig file, referenced by a relative path."""
    path = str(path)
    _check_rig(rig, path)
    base = os.path.dirname(os.path.abspath(path))
    cams = []
    for cam in rig.cameras:
        t, q = cam.model.pose()
        if inline_intrinsics:
            intr = intrinsics_dict(cam.model)
        else:
            os.makedirs(os.path.join(base, "calib"), exist_ok=True)
            intr = f"calib/{cam.name}.yaml"
            save_intrinsics(cam.model, os.path.join(base, intr))
        cams.append({"name": cam.name, "image_topic": cam.image_topic,
                     "camera_info_topic": cam.camera_info_topic, "frame_id": cam.frame_id,
                     "intrinsics": intr,
                     "pose": {"translation": [float(v) for v in t],
                              "rotation": [float(v) for v in q]}})
    doc = {"world_frame": rig.world_frame, "cameras": cams,
           "pairs": [[a, b] for a, b in rig.pairs]}
    with open(path, "w") as f:
        yaml.dump(_flowify(doc), f, Dumper=_Dumper, sort_keys=False)
