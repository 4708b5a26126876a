"""Joint sets of TransFusion: the 17 Human3.6M joints and the 20 "union" heatmap channels.

The network predicts the 20 union channels; evaluation and all our message/file formats use the 17
H36M joints, picked from the union channels by ``UNION_TO_H36M`` (official lib/dataset/joints_dataset.py union joints, multiview_h36m.py actual joints). Union channels
8 (thorax), 10 (upper_neck) and 13 (head_top) are never supervised by the official training.
"""

# The Human3.6M "actual" 17 joints, in the official output order.
JOINTS = (
    "root", "rhip", "rkne", "rank", "lhip", "lkne", "lank", "belly", "neck", "nose", "head",
    "lsho", "lelb", "lwri", "rsho", "relb", "rwri",
)

# The 20 union joints, i.e. the heatmap channel order of the network.
UNION_JOINTS = (
    "root", "rhip", "rkne", "rank", "lhip", "lkne", "lank", "belly", "thorax", "neck",
    "upper_neck", "nose", "head", "head_top", "lsho", "lelb", "lwri", "rsho", "relb", "rwri",
)

# Union channel of each H36M joint.
UNION_TO_H36M = [0, 1, 2, 3, 4, 5, 6, 7, 9, 11, 12, 14, 15, 16, 17, 18, 19]

# Union channels that carry no training signal in the official recipe.
UNSUPERVISED_UNION = (8, 10, 13)

# Children of each H36M joint (official lib/multiviews/body.py), the source of LIMBS.
_CHILDREN = [[1, 4, 7], [2], [3], [], [5], [6], [], [8], [9, 11, 14], [10], [], [12], [13], [],
             [15], [16], []]

# (parent, child) index pairs into JOINTS: the 16 bones of the H36M skeleton.
LIMBS = [(parent, child) for parent, children in enumerate(_CHILDREN) for child in children]

# Mirror image of each H36M joint (left <-> right), e.g. for flip augmentation or drawing.
FLIP_PAIRS = [(1, 4), (2, 5), (3, 6), (11, 14), (12, 15), (13, 16)]


def joint_index(name):
    """Index of an H36M joint name in JOINTS; ValueError for an unknown name."""
    try:
        return JOINTS.index(name)
    except ValueError:
        raise ValueError(f"joint_index: unknown H36M joint name {name!r}") from None


def union_index(name):
    """Index of a union joint name in UNION_JOINTS; ValueError for an unknown name."""
    try:
        return UNION_JOINTS.index(name)
    except ValueError:
        raise ValueError(f"union_index: unknown union joint name {name!r}") from None
