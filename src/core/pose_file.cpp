#include "transfusion_pose/pose_file.h"

#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

namespace transfusion_pose {

namespace {

using nlohmann::json;

[[noreturn]] void fail(const std::string& source, const std::string& where,
                       const std::string& what) {
  throw std::runtime_error(source + ": " + where + ": " + what);
}

double number(const json& value, const std::string& source, const std::string& where) {
  if (value.is_null()) return std::numeric_limits<double>::quiet_NaN();
  if (!value.is_number()) fail(source, where, "expected a number");
  return value.get<double>();
}

template <int N>
std::vector<Eigen::Matrix<double, N, 1>> points(const json& value, const std::string& source,
                                                const std::string& where) {
  if (!value.is_array()) fail(source, where, "expected a list of points");
  std::vector<Eigen::Matrix<double, N, 1>> out;
  for (size_t i = 0; i < value.size(); ++i) {
    const json& p = value[i];
    Eigen::Matrix<double, N, 1> point;
    if (p.is_null()) {
      point.setConstant(std::numeric_limits<double>::quiet_NaN());
    } else {
      if (!p.is_array() || p.size() != N)
        fail(source, where + "[" + std::to_string(i) + "]",
             "expected " + std::to_string(N) + " numbers");
      for (int k = 0; k < N; ++k) point[k] = number(p[k], source, where);
    }
    out.push_back(point);
  }
  return out;
}

std::vector<float> floats(const json& value, const std::string& source, const std::string& where) {
  if (!value.is_array()) fail(source, where, "expected a list of numbers");
  std::vector<float> out;
  for (const json& v : value) out.push_back(static_cast<float>(number(v, source, where)));
  return out;
}

json finiteOrNull(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

}  // namespace

PoseFile parsePoseFile(const std::string& json_text, const std::string& source) {
  json root;
  try {
    root = json::parse(json_text);
  } catch (const json::parse_error& e) {
    fail(source, "JSON", e.what());
  }
  if (!root.is_object()) fail(source, "top level", "expected an object");
  PoseFile file;
  if (root.contains("world_frame")) file.world_frame = root["world_frame"].get<std::string>();
  if (root.contains("joint_names")) {
    if (!root["joint_names"].is_array()) fail(source, "joint_names", "expected a list");
    for (const json& name : root["joint_names"])
      file.joint_names.push_back(name.get<std::string>());
  }
  if (!root.contains("frames") || !root["frames"].is_array())
    fail(source, "frames", "missing or not a list");
  for (const json& frame : root["frames"]) {
    FrameRecord record;
    if (!frame.is_object() || !frame.contains("id")) fail(source, "frames", "entry without an id");
    const json& id = frame["id"];
    record.id = id.is_string() ? id.get<std::string>() : id.dump();
    const std::string where = "frame " + record.id;
    if (frame.contains("joints_3d"))
      record.joints_3d = points<3>(frame["joints_3d"], source, where + " joints_3d");
    if (frame.contains("confidence"))
      record.confidence = floats(frame["confidence"], source, where + " confidence");
    if (frame.contains("num_views"))
      for (const json& n : frame["num_views"]) record.num_views.push_back(n.get<int>());
    if (frame.contains("reprojection_error"))
      record.reprojection_error =
          floats(frame["reprojection_error"], source, where + " reprojection_error");
    if (frame.contains("status"))
      for (const json& n : frame["status"]) record.status.push_back(n.get<int>());
    if (frame.contains("views")) {
      if (!frame["views"].is_object()) fail(source, where + " views", "expected an object");
      for (const auto& item : frame["views"].items()) {
        const std::string vwhere = where + " view " + item.key();
        const json& view = item.value();
        ViewRecord v;
        if (view.contains("joints_2d")) v.joints_2d = points<2>(view["joints_2d"], source, vwhere);
        if (view.contains("confidence"))
          v.confidence = floats(view["confidence"], source, vwhere + " confidence");
        if (view.contains("visible"))
          for (const json& b : view["visible"])
            v.visible.push_back(b.is_boolean() ? b.get<bool>() : b.get<double>() != 0);
        if (view.contains("crop")) {
          const std::vector<float> c = floats(view["crop"], source, vwhere + " crop");
          if (c.size() != 4) fail(source, vwhere + " crop", "expected [x, y, w, h]");
          v.has_crop = true;
          v.crop = cv::Rect2d(c[0], c[1], c[2], c[3]);
        }
        record.views[item.key()] = std::move(v);
      }
    }
    file.frames.push_back(std::move(record));
  }
  return file;
}

PoseFile readPoseFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open pose file");
  std::stringstream text;
  text << in.rdbuf();
  return parsePoseFile(text.str(), path);
}

std::string formatPoseFile(const PoseFile& file) {
  json root;
  root["world_frame"] = file.world_frame;
  root["joint_names"] = file.joint_names;
  json frames = json::array();
  for (const FrameRecord& record : file.frames) {
    json frame;
    frame["id"] = record.id;
    json joints = json::array();
    for (const Eigen::Vector3d& p : record.joints_3d)
      joints.push_back({finiteOrNull(p.x()), finiteOrNull(p.y()), finiteOrNull(p.z())});
    frame["joints_3d"] = joints;
    if (!record.confidence.empty()) frame["confidence"] = record.confidence;
    if (!record.num_views.empty()) frame["num_views"] = record.num_views;
    if (!record.reprojection_error.empty()) frame["reprojection_error"] = record.reprojection_error;
    if (!record.status.empty()) frame["status"] = record.status;
    json views = json::object();
    for (const auto& item : record.views) {
      const ViewRecord& v = item.second;
      json view;
      json joints_2d = json::array();
      for (const Eigen::Vector2d& p : v.joints_2d)
        joints_2d.push_back({finiteOrNull(p.x()), finiteOrNull(p.y())});
      view["joints_2d"] = joints_2d;
      if (!v.confidence.empty()) view["confidence"] = v.confidence;
      if (!v.visible.empty()) view["visible"] = v.visible;
      if (v.has_crop) view["crop"] = {v.crop.x, v.crop.y, v.crop.width, v.crop.height};
      views[item.first] = view;
    }
    frame["views"] = views;
    frames.push_back(frame);
  }
  root["frames"] = frames;
  return root.dump(1);
}

void writePoseFile(const PoseFile& file, const std::string& path) {
  std::ofstream out(path);
  if (!out) throw std::runtime_error(path + ": cannot write pose file");
  out << formatPoseFile(file) << "\n";
  if (!out) throw std::runtime_error(path + ": write failed");
}

}  // namespace transfusion_pose
