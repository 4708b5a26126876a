"""Where each nodelet parameter's default lives, and its value read from there.

One source per default: the C++ option struct that uses the value (a core struct, or the
nodelet's src/nodelets/*_parameters.h). This table only says which struct field that is; the
value is read from the header, so the dynamic_reconfigure files (cfg/*.cfg, which import this
module at build time), the README tables (test/python/test_parameter_docs.py) and the launch
files never carry a copy of it. No ROS imports: the .cfg generators and the tests both load it.
"""
import os
import re
from collections import namedtuple

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# header: relative to ROOT; struct: the struct's own (unqualified) name; field: the member.
# doc: the README's default cell for a parameter whose default is not a struct field (required,
# taken from the rig, ...). tunable: in the nodelet's dynamic_reconfigure .cfg.
Parameter = namedtuple("Parameter", "name header struct field doc tunable")

_PAIR = "src/nodelets/pair_fusion_parameters.h"
_TRI = "src/nodelets/triangulation_parameters.h"
_GUARD = "src/nodelets/start_guard.h"
_NET = "include/transfusion_pose/network.h"
_CROP = "include/transfusion_pose/crop_policy.h"
_SCHED = "include/transfusion_pose/pair_scheduler.h"
_FUSION = "include/transfusion_pose/pipeline.h"
_GROUP = "include/transfusion_pose/instant_grouper.h"
_TRIANG = "include/transfusion_pose/triangulation.h"
_FILTER = "include/transfusion_pose/joint_filter.h"


def _p(name, header, struct, field=None, tunable=False):
    return Parameter(name, header, struct, field or name, None, tunable)


def _doc(name, doc):
    return Parameter(name, None, None, None, doc, False)


# The C++ spelling of an enumerator -> the parameter's string for it (the nodelets' parse
# functions accept exactly these).
ENUM_NAMES = {
    "Precision::kFloat32": "fp32",
    "Precision::kBFloat16": "bf16",
    "Precision::kAuto": "auto",
    "CompressedDecoder::kAuto": "auto",
    "CompressedDecoder::kPlugin": "plugin",
    "CompressedDecoder::kOpenCv": "opencv",
    "ViewRule::kWeighted": "weighted",
    "ViewRule::kOfficial": "official",
}

_FILTER_OPTIONS = ("measurement_noise", "reprojection_scale", "process_noise", "initial_velocity",
                   "gate", "max_rejections", "max_prediction", "prediction_time_constant",
                   "max_time_jump", "bone_stiffness", "bone_window", "bone_min_samples")

NODELETS = {
    "pair_fusion": [
        _doc("rig", "required"),
        _doc("pairs", "all rig pairs"),
        _doc("<camera>/image_topic", "rig file"),
        _doc("model", "required"),
        _p("threads", _NET, "Options"),
        _p("precision", _NET, "Options"),
        _p("localiser", _PAIR, "PairFusionParameters", "localiser_path"),
        _p("subpixel", _FUSION, "PairFusionOptions", tunable=True),
        _p("subpixel_blur", _FUSION, "PairFusionOptions", tunable=True),
        _p("flip_test", _FUSION, "PairFusionOptions", tunable=True),
        _p("approximate_sync", _PAIR, "PairFusionParameters"),
        _p("queue_size", _PAIR, "PairFusionParameters"),
        _p("slop", _PAIR, "PairFusionParameters"),
        _p("image_transport", _PAIR, "PairFusionParameters"),
        _p("compressed_decoder", _PAIR, "PairFusionParameters", "decoder"),
        _p("history", _SCHED, "PairSchedulerOptions"),
        _p("max_sync_diff", _SCHED, "PairSchedulerOptions", "same_instant"),
        _p("stand_in", _PAIR, "PairFusionParameters"),
        _p("camera_timeout", _PAIR, "PairFusionParameters"),
        _p("exit_on_failure", _GUARD, "StartGuardOptions"),
        _p("use_tf", _PAIR, "PairFusionParameters"),
        _p("tf_timeout", _PAIR, "PairFusionParameters"),
        _p("track_timeout", _CROP, "CropPolicyOptions", tunable=True),
        _p("use_roi", _PAIR, "PairFusionParameters"),
        _p("roi_timeout", _CROP, "CropPolicyOptions", tunable=True),
        _p("roi_scale", _CROP, "CropPolicyOptions", tunable=True),
        _p("sync_check_period", _PAIR, "PairFusionParameters"),
    ],
    "triangulation": [
        _doc("rig", "required"),
        _doc("cameras", "all rig cameras"),
        _doc("<camera>/keypoints_topic", "`<camera>/keypoints`"),
        _doc("world_frame", "rig `world_frame`"),
        _p("body_id", _TRI, "TriangulationParameters"),
        _p("max_sync_diff", _GROUP, "InstantGrouperOptions"),
        _p("max_wait", _GROUP, "InstantGrouperOptions"),
        _p("camera_timeout", _GROUP, "InstantGrouperOptions"),
        _p("backwards_tolerance", _GROUP, "InstantGrouperOptions"),
        _p("min_views", _TRIANG, "TriangulationOptions"),
        _p("view_rule", _TRIANG, "TriangulationOptions", "rule", tunable=True),
        _p("min_confidence", _TRIANG, "TriangulationOptions", tunable=True),
        _p("max_reprojection_fraction", _TRIANG, "TriangulationOptions", tunable=True),
        _p("left_right_check", _TRIANG, "TriangulationOptions", tunable=True),
        _p("max_bone_ratio", _TRIANG, "TriangulationOptions", tunable=True),
        _p("intrinsics", _TRI, "TriangulationParameters"),
        _p("use_tf", _TRI, "TriangulationParameters"),
        _p("publish_tf", _TRI, "TriangulationParameters"),
        _p("marker_lifetime", _TRI, "TriangulationParameters"),
        _p("exit_on_failure", _GUARD, "StartGuardOptions"),
        _p("filter", _FILTER, "JointFilterOptions", "enabled"),
    ] + [_p("filter_" + o, _FILTER, "JointFilterOptions", o) for o in _FILTER_OPTIONS],
}


def parameter(nodelet, name):
    for p in NODELETS[nodelet]:
        if p.name == name:
            return p
    raise KeyError(f"{nodelet}: no parameter {name!r} in cfg/parameters.py")


def default(nodelet, name):
    """The default of ~name of `nodelet`, read from its struct field (None: not a field)."""
    p = parameter(nodelet, name)
    if p.header is None:
        return None
    return field_default(p.header, p.struct, p.field)


def tunable(nodelet):
    return [p for p in NODELETS[nodelet] if p.tunable]


# --- a small reader of C++ member initialisers ---------------------------------------------

def _strip_comments(text):
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", " ", text)


def _struct_body(text, struct):
    m = re.search(r"\bstruct\s+" + re.escape(struct) + r"\s*\{", text)
    if not m:
        return None
    depth, start = 1, m.end()
    for i in range(start, len(text)):
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        if depth == 0:
            return text[start:i]
    return None


def _split(text, separators):
    """Splits at separators outside (), [], {} and string literals; a '}' closing to the top
    level also ends a statement (a nested enum, an inline member function)."""
    parts, depth, current, quote = [], 0, [], None
    for ch in text:
        if quote:
            current.append(ch)
            quote = None if ch == quote and (len(current) < 2 or current[-2] != "\\") else quote
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        if depth == 0 and ch in separators:
            parts.append("".join(current))
            current = []
            continue
        current.append(ch)
        if depth == 0 and ch == "}":
            parts.append("".join(current))
            current = []
    parts.append("".join(current))
    return [p.strip() for p in parts if p.strip()]


def _value(expr, type_name):
    expr = expr.strip()
    if expr in ("true", "false"):
        return expr == "true"
    if expr.startswith('"') and expr.endswith('"'):
        return expr[1:-1]
    for enumerator, name in ENUM_NAMES.items():
        if expr == enumerator or expr.endswith("::" + enumerator):
            return name
    number = re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?[fF]?", expr)
    if number:
        text = expr.rstrip("fF")
        return int(text) if re.fullmatch(r"[-+]?\d+", text) else float(text)
    raise ValueError(f"cannot read the C++ initialiser {expr!r} (type {type_name})")


def field_default(header, struct, field):
    """The initialiser of `field` in `struct` of `header` (C++ literal -> Python value; an
    enumerator -> its parameter name; a std::string without one -> "")."""
    path = os.path.join(ROOT, header)
    with open(path) as f:
        body = _struct_body(_strip_comments(f.read()), struct)
    if body is None:
        raise KeyError(f"{header}: no struct {struct}")
    for statement in _split(body, ";"):
        declarators = _split(statement, ",")
        head = re.match(r"((?:[\w:<>]+\s+)+?)(\w+)\s*(=|$)", declarators[0])
        if not head:
            continue
        type_name = head.group(1).strip()
        names = [head.group(2)] + [re.match(r"\w+", d).group(0) for d in declarators[1:]
                                   if re.match(r"\w+", d)]
        if field not in names:
            continue
        declarator = declarators[names.index(field)]
        if "=" not in declarator:
            if type_name.endswith("string"):
                return ""
            raise ValueError(f"{header}: {struct}::{field} has no initialiser")
        return _value(declarator.split("=", 1)[1], type_name)
    raise KeyError(f"{header}: no field {field} in struct {struct}")


def readme_text(value):
    """How the README writes a default."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value == "":
        return '""'
    return str(value)


def add_tunable(gen, nodelet, ranges):
    """Adds `nodelet`'s tunable parameters to a dynamic_reconfigure ParameterGenerator, each with
    its struct default; ranges: name -> (type, description, min, max). Refuses a .cfg whose list
    differs from the table's tunable ones, so the README column cannot drift from the .cfg."""
    names = [p.name for p in tunable(nodelet)]
    if sorted(names) != sorted(ranges):
        raise ValueError(f"{nodelet}: the .cfg tunes {sorted(ranges)}, parameters.py {sorted(names)}")
    for name in names:
        kind, description, low, high = ranges[name]
        extra = {} if low is None else {"min": low, "max": high}
        gen.add(name, kind, 0, description, default(nodelet, name), **extra)
