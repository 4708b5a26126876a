// The triangulation's command-line flags, shared by offline_pipeline and triangulate_poses so that
// both read a flag the same way and default to the triangulation nodelet's parameters
// (TriangulationOptions).
#pragma once

#include <cmath>
#include <string>

#include "cli.h"
#include "transfusion_pose/triangulation.h"

namespace transfusion_pose {

// Usage lines of the flags below (indented as the tools' usage texts).
constexpr const char* kTriangulationFlagsUsage =
    "  --view-rule R  triangulation view rule: weighted (default) or official\n"
    "  --no-left-right-check  triangulate each view's left/right labels as the network gave\n"
    "                 them; by default they are checked against the other views first\n"
    "  --max-bone-ratio R  a joint further than R x its limb's nominal length from its parent\n"
    "                 is solved again from the views that fit (default 1.5; 0: off, the\n"
    "                 official protocol)\n"
    "  --max-reprojection-fraction F, --min-confidence C  the triangulation's outlier-view\n"
    "                 rejection (a view's reprojection error as a fraction of its crop side; 0:\n"
    "                 off) and weighted-rule threshold (defaults: TriangulationOptions, as the\n"
    "                 triangulation nodelet's ~max_reprojection_fraction, ~min_confidence)\n";

// A switch (--[no-]left-right-check): true when `flag` is one, and applied.
inline bool triangulationSwitch(const std::string& flag, TriangulationOptions& options) {
  if (flag != "--left-right-check" && flag != "--no-left-right-check") return false;
  options.left_right_check = flag == "--left-right-check";
  return true;
}

// A flag with a value: true when `flag` is one, and applied; a bad value is a usage error.
inline bool triangulationFlag(const Cli& cli, const std::string& flag, const std::string& value,
                              TriangulationOptions& options) {
  if (flag == "--view-rule") {
    if (value != "weighted" && value != "official")
      cli.usageError("--view-rule: expected weighted or official, got '" + value + "'");
    options.rule = parseViewRule(value);
  } else if (flag == "--max-bone-ratio") {
    options.max_bone_ratio = cli.parseDouble(flag, value);
    if (!std::isfinite(options.max_bone_ratio))
      cli.usageError("--max-bone-ratio: must be finite (0 or less: off)");
  } else if (flag == "--max-reprojection-fraction") {
    options.max_reprojection_fraction = cli.parseDouble(flag, value);
    if (std::isnan(options.max_reprojection_fraction))
      cli.usageError("--max-reprojection-fraction: must be a number (0 or less: off)");
  } else if (flag == "--max-reprojection-error") {
    cli.usageError(
        "--max-reprojection-error (px) is replaced by --max-reprojection-fraction: a view's "
        "reprojection error as a fraction of its crop side, so that one value fits every "
        "camera resolution and distance (default 0.05)");
  } else if (flag == "--min-confidence") {
    options.min_confidence = cli.parseDouble(flag, value);
    if (!std::isfinite(options.min_confidence)) cli.usageError("--min-confidence: must be finite");
  } else {
    return false;
  }
  return true;
}

}  // namespace transfusion_pose
