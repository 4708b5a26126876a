// The triangulation nodelet's parameters: each default is written once, here or in the core
// option struct it belongs to (InstantGrouperOptions, TriangulationOptions, JointFilterOptions),
// and every value is checked before anything starts. A bad value throws StartGuard::Failure
// naming the parameter.
#pragma once

#include <ros/ros.h>
#include <transfusion_pose/TriangulationConfig.h>

#include <cmath>
#include <string>
#include <vector>

#include "reconfigure.h"
#include "start_guard.h"
#include "transfusion_pose/instant_grouper.h"
#include "transfusion_pose/joint_filter.h"
#include "transfusion_pose/rig.h"
#include "transfusion_pose/triangulation.h"

namespace transfusion_pose {

struct TriangulationParameters {
  std::string rig_path;  // ~rig, required
  std::string body_id = "b0001", world_frame /* default: the rig's */;
  std::string intrinsics = "camera_info";  // or "rig"
  bool use_tf = true, publish_tf = true;
  double marker_lifetime = 0.25;  // s
  InstantGrouperOptions grouping;
  TriangulationOptions triangulation;
  JointFilterOptions filter;
};

inline TriangulationParameters readTriangulationParameters(const ros::NodeHandle& pnh) {
  const auto fail = [](const std::string& message) { throw StartGuard::Failure(message); };
  TriangulationParameters p;
  if (!pnh.getParam("rig", p.rig_path) || p.rig_path.empty())
    fail("~rig: required parameter (path of the rig YAML) is not set");
  pnh.param("body_id", p.body_id, p.body_id);
  if (p.body_id.size() != 5)
    ROS_WARN("%s: ~body_id '%s' is not 5 characters; hri_rviz assumes 5-character body ids",
             pnh.getNamespace().c_str(), p.body_id.c_str());
  pnh.param("world_frame", p.world_frame, p.world_frame);
  pnh.param("intrinsics", p.intrinsics, p.intrinsics);
  pnh.param("use_tf", p.use_tf, p.use_tf);
  pnh.param("publish_tf", p.publish_tf, p.publish_tf);
  pnh.param("marker_lifetime", p.marker_lifetime, p.marker_lifetime);
  InstantGrouperOptions& g = p.grouping;
  pnh.param("max_sync_diff", g.max_sync_diff, g.max_sync_diff);
  pnh.param("max_wait", g.max_wait, g.max_wait);
  pnh.param("camera_timeout", g.camera_timeout, g.camera_timeout);
  pnh.param("backwards_tolerance", g.backwards_tolerance, g.backwards_tolerance);
  TriangulationOptions& t = p.triangulation;
  pnh.param("min_views", t.min_views, t.min_views);
  g.min_views = t.min_views;
  pnh.param("min_confidence", t.min_confidence, t.min_confidence);
  pnh.param("max_reprojection_fraction", t.max_reprojection_fraction, t.max_reprojection_fraction);
  if (pnh.hasParam("max_reprojection_error"))
    ROS_WARN(
        "%s: ~max_reprojection_error (px) is replaced by ~max_reprojection_fraction (a view's "
        "reprojection error as a fraction of its crop side, so that one value fits every "
        "camera); ignoring it, ~max_reprojection_fraction is %g",
        pnh.getNamespace().c_str(), t.max_reprojection_fraction);
  pnh.param("left_right_check", t.left_right_check, t.left_right_check);
  pnh.param("max_bone_ratio", t.max_bone_ratio, t.max_bone_ratio);
  std::string rule = viewRuleName(t.rule);
  pnh.param("view_rule", rule, rule);
  try {
    t.rule = parseViewRule(rule);
  } catch (const std::invalid_argument& e) {
    fail("~" + std::string(e.what()));
  }
  pnh.param("filter", p.filter.enabled, p.filter.enabled);
  for (const JointFilterParameter& f : jointFilterParameters(p.filter)) {
    const std::string name = std::string("filter_") + f.name;
    if (f.real != nullptr) pnh.param(name, *f.real, *f.real);
    if (f.integer != nullptr) pnh.param(name, *f.integer, *f.integer);
  }
  const std::string filter_problem = jointFilterOptionsProblem(p.filter);
  if (!filter_problem.empty()) fail("~filter_" + filter_problem);  // it starts with the name
  if (p.intrinsics != "camera_info" && p.intrinsics != "rig")
    fail("~intrinsics: expected 'camera_info' or 'rig', got '" + p.intrinsics + "'");
  const std::pair<const char*, double> positive[] = {{"max_wait", g.max_wait},
                                                     {"camera_timeout", g.camera_timeout},
                                                     {"backwards_tolerance", g.backwards_tolerance},
                                                     {"marker_lifetime", p.marker_lifetime}};
  for (const auto& v : positive)
    if (!(v.second > 0))
      fail(std::string("~") + v.first + ": must be > 0, got " + std::to_string(v.second));
  if (!(g.max_sync_diff >= 0))
    fail("~max_sync_diff: must be >= 0, got " + std::to_string(g.max_sync_diff));
  if (t.min_views < 2) fail("~min_views: must be >= 2, got " + std::to_string(t.min_views));
  if (!std::isfinite(t.max_bone_ratio))
    fail("~max_bone_ratio: must be finite (<= 0 disables the check), got " +
         std::to_string(t.max_bone_ratio));
  return p;
}

// The run-time tunable parameters (cfg/Triangulation.cfg) as they are in force.
inline TriangulationConfig toConfig(const TriangulationOptions& t) {
  TriangulationConfig c;
  c.view_rule = viewRuleName(t.rule);
  c.min_confidence = t.min_confidence;
  c.max_reprojection_fraction = t.max_reprojection_fraction;
  c.left_right_check = t.left_right_check;
  c.max_bone_ratio = t.max_bone_ratio;
  return c;
}

// A dynamic_reconfigure request, under the nodelet's lock (the next instant uses it); a view
// rule the core does not know is refused by name.
inline void applyConfig(TriangulationConfig& r, const TriangulationConfig& now,
                        TriangulationOptions& t, std::vector<Refusal>* refused) {
  take("view_rule", r.view_rule, now.view_rule, refused,
       [&](const std::string& v) { t.rule = parseViewRule(v); });
  take("min_confidence", r.min_confidence, now.min_confidence, refused,
       [&](double v) { t.min_confidence = v; });
  take("max_reprojection_fraction", r.max_reprojection_fraction, now.max_reprojection_fraction,
       refused, [&](double v) { t.max_reprojection_fraction = v; });
  take("left_right_check", r.left_right_check, now.left_right_check, refused,
       [&](bool v) { t.left_right_check = v; });
  take("max_bone_ratio", r.max_bone_ratio, now.max_bone_ratio, refused,
       [&](double v) { t.max_bone_ratio = v; });
}

// ~cameras: the subset of the rig's cameras to expect (default all), each checked against the rig.
inline std::vector<std::string> selectCameras(const ros::NodeHandle& pnh, const Rig& rig,
                                              const std::string& rig_path) {
  std::vector<std::string> names;
  if (!pnh.getParam("cameras", names))
    for (const auto& c : rig.cameras) names.push_back(c.name);
  if (names.size() < 2)
    throw StartGuard::Failure("~cameras: need at least 2 cameras, got " +
                              std::to_string(names.size()));
  for (const std::string& name : names)
    if (rig.index(name) < 0)
      throw StartGuard::Failure("~cameras: '" + name + "' is not a camera of " + rig_path);
  return names;
}

}  // namespace transfusion_pose
