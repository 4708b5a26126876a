// Rig loader: the shipped H36M S9 rig reproduces H36M's own projection, a valid fixture with
// inline and relative-file intrinsics loads, and every malformed fixture is a clear RigError.
#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "transfusion_pose/rig.h"

using namespace transfusion_pose;

namespace {

const std::string kSource = TRANSFUSION_POSE_SOURCE_DIR;
const std::string kFixtures = kSource + "/test/data/rigs/";
const std::string kH36mRig = kSource + "/config/rigs/h36m_s9.yaml";
const std::string kH36mJson = kSource + "/config/h36m/h36m_cameras.json";  // vendored

// H36M calibration of one camera, in the dataset's own convention (mm, world -> camera R).
struct H36mCamera {
  Eigen::Matrix3d R;
  Eigen::Vector3d T;
  double f[2], c[2], k[3], p[2];
};

// H36M-Toolbox project_point_radial (H36M-Toolbox camera_data.pkl / project_point_radial), world mm
// -> distorted pixels.
Eigen::Vector2d h36mProject(const H36mCamera& cam, const Eigen::Vector3d& X_mm) {
  const Eigen::Vector3d Xc = cam.R * (X_mm - cam.T);
  const double x = Xc.x() / Xc.z(), y = Xc.y() / Xc.z();
  const double r2 = x * x + y * y;
  const double radial = 1 + cam.k[0] * r2 + cam.k[1] * r2 * r2 + cam.k[2] * r2 * r2 * r2;
  const double tan = 2 * cam.p[0] * y + 2 * cam.p[1] * x;
  const double xd = x * (radial + tan) + cam.p[1] * r2;
  const double yd = y * (radial + tan) + cam.p[0] * r2;
  return {cam.f[0] * xd + cam.c[0], cam.f[1] * yd + cam.c[1]};
}

// S9 cam1 (serial 54138969) from config/h36m/h36m_cameras.json, inlined.
H36mCamera s9cam1() {
  H36mCamera c;
  c.R << -0.9033486204435297, 0.4269119782787646, 0.04132109321984796, 0.04153061098352977,
      0.182951140059007, -0.9822444139329296, -0.4268916470184284, -0.8855930460167476,
      -0.18299857527497945;
  c.T << 2044.45852504166, 4935.11727984793, 1481.22752752863;
  c.f[0] = 1145.04940458804, c.f[1] = 1143.78109572365;
  c.c[0] = 512.541504956548, c.c[1] = 515.4514869776;
  c.k[0] = -0.207098910824901, c.k[1] = 0.247775183068982, c.k[2] = -0.00307515035078854;
  c.p[0] = -0.00142447157470321, c.p[1] = -0.000975698859470499;
  return c;
}

// World points (mm) spread over the field of view of an H36M camera.
std::vector<Eigen::Vector3d> pointsInView(const H36mCamera& cam) {
  std::vector<Eigen::Vector3d> out;
  for (double u = -20; u <= 1020; u += 130)
    for (double v = -20; v <= 1020; v += 130)
      for (double depth : {2500.0, 4700.0, 7000.0}) {
        const Eigen::Vector3d xc((u - cam.c[0]) / cam.f[0] * depth,
                                 (v - cam.c[1]) / cam.f[1] * depth, depth);
        out.push_back(cam.R.transpose() * xc + cam.T);
      }
  return out;
}

double worstPixelError(const RigCamera& rc, const H36mCamera& ref) {
  const CameraModel model = rc.model();
  double worst = 0;
  for (const Eigen::Vector3d& X_mm : pointsInView(ref))
    worst = std::max(worst, (model.project(X_mm / 1000.0) - h36mProject(ref, X_mm)).norm());
  return worst;
}

template <typename F>
std::string rigErrorOf(F&& f) {
  try {
    f();
  } catch (const RigError& e) {
    return e.what();
  }
  ADD_FAILURE() << "expected RigError";
  return "";
}

}  // namespace

TEST(Rig, ShippedH36mRigLoads) {
  const Rig rig = loadRig(kH36mRig);
  EXPECT_EQ(rig.world_frame, "world");
  ASSERT_EQ(rig.cameras.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    const std::string name = "cam" + std::to_string(i + 1);
    const RigCamera& c = rig.cameras[i];
    EXPECT_EQ(c.name, name);
    EXPECT_EQ(c.image_topic, "/" + name + "/image_raw");
    EXPECT_EQ(c.camera_info_topic, "/" + name + "/camera_info");
    EXPECT_EQ(c.frame_id, name + "_optical_frame");
    EXPECT_EQ(c.intrinsics.distortion_model, "plumb_bob");
    EXPECT_EQ(c.intrinsics.D.size(), 5u);
    EXPECT_EQ(c.intrinsics.width, 1000);
    EXPECT_EQ(rig.index(name), i);
  }
  EXPECT_EQ(rig.cameras[0].intrinsics.height, 1002);
  EXPECT_EQ(rig.cameras[1].intrinsics.height, 1000);
  EXPECT_EQ(rig.cameras[3].intrinsics.height, 1002);
  using P = std::pair<std::string, std::string>;
  EXPECT_EQ(rig.pairs, (std::vector<P>{P("cam1", "cam3"), P("cam2", "cam4")}));
  EXPECT_LT((rig.camera("cam1").world_T_cam.translation() -
             Eigen::Vector3d(2.04445852504166, 4.93511727984793, 1.48122752752863))
                .norm(),
            1e-12);
}

TEST(Rig, ShippedRigProjectsLikeTheH36mFormula) {
  const Rig rig = loadRig(kH36mRig);
  EXPECT_LT(worstPixelError(rig.camera("cam1"), s9cam1()), 1e-6);
  // A point at the world origin, 1 m up, lands in the image of every camera.
  for (const RigCamera& rc : rig.cameras) {
    const Eigen::Vector2d uv = rc.model().project(Eigen::Vector3d(0, 0, 1));
    EXPECT_GT(uv.x(), 0);
    EXPECT_LT(uv.x(), 1000);
    EXPECT_GT(uv.y(), 0);
    EXPECT_LT(uv.y(), 1002);
  }
}

TEST(Rig, ShippedRigMatchesEveryS9CameraOfTheJson) {
  std::ifstream file(kH36mJson);
  ASSERT_TRUE(file) << kH36mJson << " is missing from the repository";
  const nlohmann::json s9 = nlohmann::json::parse(file).at("S9");
  const Rig rig = loadRig(kH36mRig);
  for (const RigCamera& rc : rig.cameras) {
    const nlohmann::json& j = s9.at(rc.name);
    H36mCamera ref;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) ref.R(r, c) = j.at("R_world_to_camera")[r][c].get<double>();
      ref.T[r] = j.at("T_camera_center_mm")[r].get<double>();
      ref.k[r] = j.at("k")[r].get<double>();
    }
    for (int i = 0; i < 2; ++i) {
      ref.f[i] = j.at("f")[i].get<double>();
      ref.c[i] = j.at("c")[i].get<double>();
      ref.p[i] = j.at("p")[i].get<double>();
    }
    EXPECT_LT(worstPixelError(rc, ref), 1e-6) << rc.name;
    EXPECT_EQ(rc.intrinsics.height, j.at("image_size_wh")[1].get<int>()) << rc.name;
  }
}

TEST(Rig, ValidFixtureWithInlineAndFileIntrinsics) {
  const Rig rig = loadRig(kFixtures + "valid_two_cameras.yaml");
  ASSERT_EQ(rig.cameras.size(), 2u);
  const RigCamera& left = rig.camera("left");
  const RigCamera& right = rig.camera("right");
  EXPECT_DOUBLE_EQ(left.intrinsics.K(0, 0), 500.0);
  EXPECT_EQ(left.intrinsics.D, (std::vector<double>{-0.1, 0.01, 0.0, 0.0, 0.0}));
  // The relative path resolved against the rig file's directory.
  EXPECT_DOUBLE_EQ(right.intrinsics.K(0, 0), 510.0);
  EXPECT_DOUBLE_EQ(right.intrinsics.K(1, 2), 241.0);
  EXPECT_EQ(right.intrinsics.distortion_model, "rational_polynomial");
  EXPECT_EQ(right.intrinsics.D.size(), 8u);
  // The slightly non-unit quaternion was normalised into a rotation.
  const Eigen::Matrix3d R = left.world_T_cam.linear();
  EXPECT_LT((R * R.transpose() - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
  // Both cameras look at the origin between them (optical z = -x for left, +x for right).
  EXPECT_LT((R.col(2) - Eigen::Vector3d(-1, 0, 0)).norm(), 1e-3);
  EXPECT_LT((right.world_T_cam.linear().col(2) - Eigen::Vector3d(1, 0, 0)).norm(), 1e-12);
  const Eigen::Vector2d uv = right.model().project(Eigen::Vector3d(0, 0, 1.5));
  EXPECT_NEAR(uv.x(), 318.5, 1e-9);
  EXPECT_NEAR(uv.y(), 241.0, 1e-9);
  EXPECT_EQ(rig.index("nobody"), -1);
  const std::string unknown = rigErrorOf([&] { rig.camera("nobody"); });
  EXPECT_NE(unknown.find(rig.source), std::string::npos) << unknown;  // names the file
  EXPECT_NE(unknown.find("'nobody'"), std::string::npos) << unknown;
  // The same calibration file read on its own.
  const CameraIntrinsics direct = loadCalibrationYaml(kFixtures + "calib/right.yaml");
  EXPECT_EQ(direct.K, right.intrinsics.K);
  EXPECT_EQ(direct.D, right.intrinsics.D);
  EXPECT_EQ(direct.width, 640);
  EXPECT_EQ(direct.height, 480);
}

// Every fixture of test/data/rigs against test/data/rigs/errors.yaml, which test_rig.py reads too:
// both loaders accept the same files and name the same file, camera and key for the rest.
TEST(Rig, FixturesAsErrorsYamlSays) {
  const YAML::Node table = YAML::LoadFile(kFixtures + "errors.yaml");
  std::set<std::string> listed;
  for (const auto& valid : table["valid"]) {
    listed.insert(valid.as<std::string>());
    setenv("ROS_HOME", (kFixtures + "ros_home").c_str(), 1);
    setenv("ROS_PACKAGE_PATH", kSource.c_str(), 1);
    EXPECT_NO_THROW(loadRig(kFixtures + valid.as<std::string>())) << valid.as<std::string>();
  }
  for (const auto& entry : table["errors"]) {
    const std::string file = entry.first.as<std::string>();
    listed.insert(file);
    const std::string message = rigErrorOf([&] { loadRig(kFixtures + file); });
    EXPECT_NE(message.find(file), std::string::npos) << message;
    const YAML::Node spec = entry.second;
    if (!spec["camera"].IsNull()) {
      EXPECT_NE(message.find("'" + spec["camera"].as<std::string>() + "'"), std::string::npos)
          << message;
    }
    if (!spec["key"].IsNull()) {
      EXPECT_NE(message.find(spec["key"].as<std::string>()), std::string::npos) << message;
    }
    for (const auto& word : spec["words"])
      EXPECT_NE(message.find(word.as<std::string>()), std::string::npos)
          << message << "\n  lacks: " << word.as<std::string>();
  }
  for (const auto& f : std::filesystem::directory_iterator(kFixtures))
    if (f.path().extension() == ".yaml" && f.path().filename() != "errors.yaml") {
      EXPECT_TRUE(listed.count(f.path().filename().string())) << f.path() << " not in errors.yaml";
    }
  EXPECT_NE(rigErrorOf([&] { loadRig(kFixtures + "no_such_rig.yaml"); }).find("cannot open"),
            std::string::npos);
}

TEST(Rig, CalibrationFileErrorsNameTheFile) {
  const std::string message =
      rigErrorOf([&] { loadCalibrationYaml(kFixtures + "calib/no_distortion_model.yaml"); });
  EXPECT_NE(message.find("calibration file"), std::string::npos) << message;
  EXPECT_NE(message.find("no_distortion_model.yaml"), std::string::npos) << message;
  EXPECT_NE(message.find("'distortion_model'"), std::string::npos) << message;
  EXPECT_NE(
      rigErrorOf([&] { loadCalibrationYaml(kFixtures + "calib/none.yaml"); }).find("cannot open"),
      std::string::npos);
}

// Shared with test/python/test_rig.py (test_calibration_urls_resolve_like_camera_info_manager).
TEST(Rig, CalibrationUrlsResolveLikeCameraInfoManager) {
  setenv("ROS_HOME", (kFixtures + "ros_home").c_str(), 1);
  setenv("ROS_PACKAGE_PATH", ("/nonexistent:" + kSource).c_str(), 1);
  const Rig rig = loadRig(kFixtures + "calibration_urls.yaml");
  EXPECT_NEAR(rig.camera("left").intrinsics.K(0, 0), 520.0, 1e-12);
  EXPECT_NEAR(rig.camera("right").intrinsics.K(0, 0), 510.0, 1e-12);
  const auto message = [](const std::string& file) {
    try {
      loadRig(kFixtures + file);
    } catch (const RigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const std::string scheme = message("unsupported_url.yaml");
  EXPECT_NE(scheme.find("camera 'left'"), std::string::npos) << scheme;
  EXPECT_NE(scheme.find("unsupported URL scheme"), std::string::npos) << scheme;
  setenv("ROS_PACKAGE_PATH", "/nonexistent", 1);
  const std::string package = message("calibration_urls.yaml");
  EXPECT_NE(package.find("camera 'right'"), std::string::npos) << package;
  EXPECT_NE(package.find("package 'transfusion_pose' not found"), std::string::npos) << package;
  EXPECT_EQ(resolveCalibrationUrl("calib/x.yaml", "/rigs", "c"), "/rigs/calib/x.yaml");
  EXPECT_EQ(resolveCalibrationUrl("file:///abs/${NAME}.yaml", "/rigs", "c"), "/abs/c.yaml");
}
