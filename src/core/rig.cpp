#include "transfusion_pose/rig.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <set>
#include <sstream>

namespace transfusion_pose {
namespace {

// A quaternion whose norm is this close to 1 is normalised (printed calibrations lose digits);
// anything further off is a mistake in the file.
constexpr double kQuaternionNormTolerance = 1e-3;

// Where an error happened: "rig file 'x': camera 'cam1'" etc. Every error names a key too.
struct Context {
  std::string where;
  [[noreturn]] void fail(const std::string& key, const std::string& what) const {
    throw RigError(where + ": key '" + key + "': " + what);
  }
};

std::string join(const std::string& parent, const std::string& key) {
  return parent.empty() ? key : parent + "." + key;
}

YAML::Node child(const YAML::Node& map, const std::string& parent, const std::string& key,
                 const Context& ctx) {
  if (!map.IsMap()) ctx.fail(parent.empty() ? "<root>" : parent, "expected a mapping");
  const YAML::Node node = map[key];
  if (!node || node.IsNull()) ctx.fail(join(parent, key), "missing");
  return node;
}

std::string text(const YAML::Node& node, const std::string& key, const Context& ctx) {
  if (!node.IsScalar()) ctx.fail(key, "expected a string");
  const std::string value = node.as<std::string>();
  if (value.empty()) ctx.fail(key, "must not be empty");
  return value;
}

double number(const YAML::Node& node, const std::string& key, const Context& ctx) {
  if (!node.IsScalar()) ctx.fail(key, "expected a number");
  double value = 0.0;
  if (!YAML::convert<double>::decode(node, value))
    ctx.fail(key, "expected a number, got '" + node.Scalar() + "'");
  if (!std::isfinite(value)) ctx.fail(key, "must be finite, got '" + node.Scalar() + "'");
  return value;
}

int integer(const YAML::Node& node, const std::string& key, const Context& ctx) {
  int value = 0;
  if (!node.IsScalar() || !YAML::convert<int>::decode(node, value))
    ctx.fail(key, "expected an integer");
  return value;
}

std::vector<double> numbers(const YAML::Node& node, const std::string& key, const Context& ctx) {
  if (!node.IsSequence()) ctx.fail(key, "expected a list of numbers");
  std::vector<double> out;
  for (size_t i = 0; i < node.size(); ++i)
    out.push_back(number(node[i], key + "[" + std::to_string(i) + "]", ctx));
  return out;
}

// camera_calibration_parsers matrix {rows, cols, data}; rows*cols must equal the data length.
std::vector<double> matrix(const YAML::Node& map, const std::string& key, const Context& ctx,
                           int* rows_out = nullptr, int* cols_out = nullptr) {
  const YAML::Node node = child(map, "", key, ctx);
  const int rows = integer(child(node, key, "rows", ctx), key + ".rows", ctx);
  const int cols = integer(child(node, key, "cols", ctx), key + ".cols", ctx);
  const std::vector<double> data = numbers(child(node, key, "data", ctx), key + ".data", ctx);
  if (rows < 0 || cols < 0 || static_cast<size_t>(rows) * cols != data.size())
    ctx.fail(key + ".data", std::to_string(data.size()) + " values for a " + std::to_string(rows) +
                                "x" + std::to_string(cols) + " matrix");
  if (rows_out) *rows_out = rows;
  if (cols_out) *cols_out = cols;
  return data;
}

int distortionCount(const std::string& model) {
  if (model.empty() || model == "none") return 0;
  if (model == "plumb_bob") return 5;
  if (model == "rational_polynomial") return 8;
  return -1;
}

CameraIntrinsics parseIntrinsics(const YAML::Node& node, const Context& ctx) {
  if (!node.IsMap())
    ctx.fail("intrinsics",
             "not a calibration mapping (camera_calibration_parsers keys image_width, "
             "camera_matrix, distortion_model, ...) nor a file path");
  CameraIntrinsics in;
  in.width = integer(child(node, "", "image_width", ctx), "image_width", ctx);
  in.height = integer(child(node, "", "image_height", ctx), "image_height", ctx);
  if (in.width <= 0) ctx.fail("image_width", "must be positive");
  if (in.height <= 0) ctx.fail("image_height", "must be positive");
  if (in.width > RigLimits::kMaxImageSide || in.height > RigLimits::kMaxImageSide)
    ctx.fail("image_width", "implausible image size " + std::to_string(in.width) + "x" +
                                std::to_string(in.height) + " (at most " +
                                std::to_string(RigLimits::kMaxImageSide) + " px a side)");

  int rows = 0, cols = 0;
  const std::vector<double> K = matrix(node, "camera_matrix", ctx, &rows, &cols);
  if (rows != 3 || cols != 3 || K.size() != 9)
    ctx.fail("camera_matrix", "must be 3x3 (9 values), got " + std::to_string(rows) + "x" +
                                  std::to_string(cols) + " with " + std::to_string(K.size()) +
                                  " values");
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) in.K(r, c) = K[3 * r + c];
  if (!(in.K(0, 0) > 0) || !(in.K(1, 1) > 0))
    ctx.fail("camera_matrix", "focal lengths must be positive");
  if (in.K(0, 0) > RigLimits::kMaxFocalPx || in.K(1, 1) > RigLimits::kMaxFocalPx) {
    std::ostringstream what;
    what << "implausible focal length fx=" << in.K(0, 0) << " fy=" << in.K(1, 1) << " (at most "
         << RigLimits::kMaxFocalPx << " px)";
    ctx.fail("camera_matrix", what.str());
  }
  // The crops, GPE rays and cv::undistortPoints all assume square pixel axes.
  if (std::abs(in.K(0, 1)) > 1e-9) {
    std::ostringstream what;
    what << "skew K[0][1] = " << in.K(0, 1) << " is not supported (must be 0)";
    ctx.fail("camera_matrix", what.str());
  }

  const YAML::Node model = child(node, "", "distortion_model", ctx);
  if (!model.IsScalar()) ctx.fail("distortion_model", "expected a string");
  in.distortion_model = model.as<std::string>();
  const int expected = distortionCount(in.distortion_model);
  if (expected < 0)
    ctx.fail("distortion_model", "unknown model '" + in.distortion_model +
                                     "' (expected plumb_bob, rational_polynomial or none)");
  in.D = matrix(node, "distortion_coefficients", ctx);
  if (static_cast<int>(in.D.size()) != expected)
    ctx.fail("distortion_coefficients", in.distortion_model + " needs " + std::to_string(expected) +
                                            " coefficients, got " + std::to_string(in.D.size()));
  for (size_t i = 0; i < in.D.size(); ++i)
    if (std::abs(in.D[i]) > RigLimits::kMaxDistortion) {
      std::ostringstream what;
      what << "implausible distortion coefficient [" << i << "] = " << in.D[i] << " (|d| at most "
           << RigLimits::kMaxDistortion << ")";
      ctx.fail("distortion_coefficients", what.str());
    }
  return in;
}

YAML::Node loadYaml(const std::string& path, const Context& ctx) {
  std::error_code ec;
  // yaml-cpp reads a directory as an empty stream and fails with basic_filebuf::underflow.
  if (std::filesystem::is_directory(path, ec))
    throw RigError(ctx.where + ": is a directory, not a file");
  try {
    return YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw RigError(ctx.where + ": cannot open the file");
  } catch (const YAML::Exception& e) {
    throw RigError(ctx.where + ": not valid YAML: " + e.what());
  }
}

Eigen::Isometry3d parsePose(const YAML::Node& camera, const Context& ctx) {
  const YAML::Node pose = child(camera, "", "pose", ctx);
  const std::vector<double> t =
      numbers(child(pose, "pose", "translation", ctx), "pose.translation", ctx);
  if (t.size() != 3) ctx.fail("pose.translation", "expected [x, y, z]");
  if (std::hypot(t[0], t[1], t[2]) > RigLimits::kMaxTranslationM) {
    std::ostringstream what;
    what << "implausible translation [" << t[0] << ", " << t[1] << ", " << t[2] << "] (at most "
         << RigLimits::kMaxTranslationM << " m from the origin: metres, not mm?)";
    ctx.fail("pose.translation", what.str());
  }
  const std::vector<double> q = numbers(child(pose, "pose", "rotation", ctx), "pose.rotation", ctx);
  if (q.size() != 4) ctx.fail("pose.rotation", "expected a quaternion [qx, qy, qz, qw]");
  Eigen::Quaterniond quaternion(q[3], q[0], q[1], q[2]);
  const double norm = quaternion.norm();
  if (std::abs(norm - 1.0) > kQuaternionNormTolerance) {
    std::ostringstream s;
    s << "not a unit quaternion (norm " << norm << ")";
    ctx.fail("pose.rotation", s.str());
  }
  quaternion.normalize();
  Eigen::Isometry3d world_T_cam = Eigen::Isometry3d::Identity();
  world_T_cam.linear() = quaternion.toRotationMatrix();
  world_T_cam.translation() = Eigen::Vector3d(t[0], t[1], t[2]);
  return world_T_cam;
}

void replaceAll(std::string& s, const std::string& from, const std::string& to) {
  for (size_t at = s.find(from); at != std::string::npos; at = s.find(from, at + to.size()))
    s.replace(at, from.size(), to);
}

// The <name> of dir/package.xml, "" when there is none.
std::string packageName(const std::filesystem::path& dir) {
  std::ifstream in(dir / "package.xml");
  if (!in) return "";
  std::stringstream text;
  text << in.rdbuf();
  std::smatch m;
  const std::string xml = text.str();
  static const std::regex name_tag(R"(<name>\s*([^<\s]+)\s*</name>)");
  return std::regex_search(xml, m, name_tag) ? m[1].str() : "";
}

// rospack's crawl, bounded: <root>/<pkg> first (Debian's /usr/share/<pkg>), then the tree below,
// not descending into packages, hidden folders or CATKIN_IGNOREd ones.
std::filesystem::path findPackage(const std::filesystem::path& root, const std::string& pkg,
                                  int depth) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (packageName(root) == pkg) return root;
  if (packageName(root / pkg) == pkg) return root / pkg;
  if (depth == 0 || fs::exists(root / "package.xml", ec) || fs::exists(root / "CATKIN_IGNORE", ec))
    return {};
  for (fs::directory_iterator it(root, ec), end; !ec && it != end; it.increment(ec)) {
    if (!it->is_directory(ec) || it->path().filename().string().rfind('.', 0) == 0) continue;
    const fs::path found = findPackage(it->path(), pkg, depth - 1);
    if (!found.empty()) return found;
  }
  return {};
}

RigCamera parseCamera(const YAML::Node& node, size_t index, const std::filesystem::path& rig_dir,
                      const std::string& file) {
  Context ctx{"rig file '" + file + "': camera #" + std::to_string(index)};
  if (!node.IsMap()) ctx.fail("cameras[" + std::to_string(index) + "]", "expected a mapping");
  RigCamera camera;
  camera.name = text(child(node, "", "name", ctx), "name", ctx);
  ctx.where = "rig file '" + file + "': camera '" + camera.name + "'";
  camera.image_topic = text(child(node, "", "image_topic", ctx), "image_topic", ctx);
  camera.camera_info_topic =
      text(child(node, "", "camera_info_topic", ctx), "camera_info_topic", ctx);
  camera.frame_id = text(child(node, "", "frame_id", ctx), "frame_id", ctx);

  const YAML::Node intrinsics = child(node, "", "intrinsics", ctx);
  if (intrinsics.IsScalar()) {
    // A camera_calibration_parsers file: a path relative to the rig file, or a URL.
    std::string calib;
    try {
      calib = resolveCalibrationUrl(intrinsics.as<std::string>(), rig_dir.string(), camera.name);
    } catch (const RigError& e) {
      ctx.fail("intrinsics", e.what());
    }
    const Context calib_ctx{ctx.where + ": intrinsics file '" + calib + "'"};
    camera.intrinsics = parseIntrinsics(loadYaml(calib, calib_ctx), calib_ctx);
  } else {
    const Context inline_ctx{ctx.where + ": inline intrinsics"};
    camera.intrinsics = parseIntrinsics(intrinsics, inline_ctx);
  }
  camera.world_T_cam = parsePose(node, ctx);
  try {
    (void)camera.model();  // the camera model's own checks (K layout, rigid pose, ...)
  } catch (const std::invalid_argument& e) {
    ctx.fail("intrinsics/pose", e.what());
  }
  return camera;
}

}  // namespace

std::string resolveCalibrationUrl(const std::string& url, const std::string& base_dir,
                                  const std::string& camera_name) {
  std::string path = url;
  const char* ros_home = std::getenv("ROS_HOME");
  const char* home = std::getenv("HOME");
  replaceAll(path, "${NAME}", camera_name);
  replaceAll(path, "${ROS_HOME}",
             ros_home && *ros_home ? ros_home : std::string(home ? home : "") + "/.ros");
  const std::string file = "file://", package = "package://";
  if (path.rfind(file, 0) == 0) return path.substr(file.size());
  if (path.rfind(package, 0) == 0) {
    const std::string rest = path.substr(package.size());
    const std::string pkg = rest.substr(0, rest.find('/'));
    const std::string inside = rest.size() > pkg.size() ? rest.substr(pkg.size() + 1) : "";
    const char* env = std::getenv("ROS_PACKAGE_PATH");
    std::stringstream roots(env ? env : "");
    for (std::string root; std::getline(roots, root, ':');) {
      if (root.empty()) continue;
      const std::filesystem::path dir = findPackage(root, pkg, 3);
      if (!dir.empty()) return (dir / inside).string();
    }
    throw RigError("'" + url + "': package '" + pkg + "' not found on ROS_PACKAGE_PATH ('" +
                   (env ? env : "") + "')");
  }
  static const std::regex scheme(R"(^[A-Za-z][A-Za-z0-9+.-]*://)");
  if (std::regex_search(path, scheme))
    throw RigError("'" + url + "': unsupported URL scheme (file:// and package:// are)");
  const std::filesystem::path p(path);
  return (p.is_relative() ? std::filesystem::path(base_dir) / p : p).string();
}

int Rig::index(const std::string& camera_name) const {
  for (size_t i = 0; i < cameras.size(); ++i)
    if (cameras[i].name == camera_name) return static_cast<int>(i);
  return -1;
}

const RigCamera& Rig::camera(const std::string& camera_name) const {
  const int i = index(camera_name);
  if (i < 0)
    throw RigError((source.empty() ? std::string("rig") : "rig file '" + source + "'") +
                   ": no camera named '" + camera_name + "'");
  return cameras[i];
}

CameraIntrinsics loadCalibrationYaml(const std::string& path) {
  const Context ctx{"calibration file '" + path + "'"};
  return parseIntrinsics(loadYaml(path, ctx), ctx);
}

Rig loadRig(const std::string& path) {
  const Context ctx{"rig file '" + path + "'"};
  const YAML::Node root = loadYaml(path, ctx);
  if (!root.IsMap()) ctx.fail("<root>", "expected a mapping with world_frame, cameras, pairs");
  Rig rig;
  rig.world_frame = text(child(root, "", "world_frame", ctx), "world_frame", ctx);

  const YAML::Node cameras = child(root, "", "cameras", ctx);
  if (!cameras.IsSequence() || cameras.size() == 0)
    ctx.fail("cameras", "expected a non-empty list of cameras");
  const std::filesystem::path rig_dir = std::filesystem::path(path).parent_path();
  for (size_t i = 0; i < cameras.size(); ++i) {
    RigCamera camera = parseCamera(cameras[i], i, rig_dir, path);
    if (rig.index(camera.name) >= 0)
      ctx.fail("cameras[" + std::to_string(i) + "].name",
               "duplicate camera name '" + camera.name + "'");
    rig.cameras.push_back(std::move(camera));
  }

  const YAML::Node pairs = child(root, "", "pairs", ctx);
  if (!pairs.IsSequence()) ctx.fail("pairs", "expected a list of [camera, camera] pairs");
  std::set<std::pair<std::string, std::string>> seen;
  for (size_t i = 0; i < pairs.size(); ++i) {
    const std::string key = "pairs[" + std::to_string(i) + "]";
    const YAML::Node pair = pairs[i];
    if (!pair.IsSequence() || pair.size() != 2) ctx.fail(key, "expected [camera, camera]");
    const std::string a = text(pair[0], key + "[0]", ctx), b = text(pair[1], key + "[1]", ctx);
    for (const std::string& name : {a, b})
      if (rig.index(name) < 0) ctx.fail(key, "unknown camera '" + name + "'");
    if (a == b) ctx.fail(key, "pairs camera '" + a + "' with itself");
    if (!seen.insert(std::minmax(a, b)).second)
      ctx.fail(key, "duplicate pair [" + a + ", " + b + "]");
    rig.pairs.emplace_back(a, b);
  }
  rig.source = path;
  return rig;
}

}  // namespace transfusion_pose
