// The C++ side of test/data/parity/geometry.json (written by make_geometry.py from the Python
// package; test/python/test_parity.py checks the package against the same numbers): crops and
// the root box rule, GPE rays in the world and pair frames, the flip test's mirrored rays and
// channel table, projection and undistortion, heatmap decoding with and without the sub-cell
// refinement.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>

#include "transfusion_pose/crop.h"
#include "transfusion_pose/flip_test.h"
#include "transfusion_pose/gpe.h"
#include "transfusion_pose/heatmap_decoding.h"
#include "transfusion_pose/rig.h"

namespace tp = transfusion_pose;

namespace {

const std::string kSource = TRANSFUSION_POSE_SOURCE_DIR;

nlohmann::json fixture() {
  std::ifstream in(kSource + "/test/data/parity/geometry.json");
  return nlohmann::json::parse(in);
}

Eigen::Vector3d vec3(const nlohmann::json& j) {
  return Eigen::Vector3d(j[0].get<double>(), j[1].get<double>(), j[2].get<double>());
}

void expectRays(const cv::Mat& rays, const nlohmann::json& tokens, const nlohmann::json& want,
                const std::string& what) {
  for (size_t k = 0; k < tokens.size(); ++k)
    for (int d = 0; d < 3; ++d)
      EXPECT_NEAR(rays.at<float>(tokens[k].get<int>(), d), want[k][d].get<double>(), 2e-7)
          << what << " token " << tokens[k] << " axis " << d;
}

}  // namespace

TEST(Parity, GeometryMatchesTheSharedFixture) {
  const nlohmann::json doc = fixture();
  ASSERT_GE(doc["cases"].size(), 3u);
  for (const auto& c : doc["cases"]) {
    const tp::Rig rig = tp::loadRig(kSource + "/" + c["rig"].get<std::string>());
    const tp::CameraModel a = rig.camera(c["pair"][0].get<std::string>()).model();
    const tp::CameraModel b = rig.camera(c["pair"][1].get<std::string>()).model();
    const std::string where = c["rig"].get<std::string>() + " " + c["pair"][0].get<std::string>();
    const Eigen::Matrix3d M = tp::pairFrame(a, b);
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k)
        EXPECT_NEAR(M(r, k), c["pair_frame"][r][k].get<double>(), 1e-12) << where;
    const int size = c["size"].get<int>(), stride = c["stride"].get<int>();
    for (const auto& view : c["views"]) {
      const tp::CameraModel cam = rig.camera(view["camera"].get<std::string>()).model();
      for (const auto& cj : view["crops"]) {
        const tp::Crop crop = cj["kind"] == "root"
                                  ? tp::Crop::fromRoot(cam, vec3(c["root"]), size)
                                  : tp::Crop(Eigen::Vector2d(cj["center"][0].get<double>(),
                                                             cj["center"][1].get<double>()),
                                             cj["side"].get<double>(), size);
        const std::string what = where + " " + cam.name() + " " + cj["kind"].get<std::string>();
        EXPECT_NEAR(crop.centre().x(), cj["center"][0].get<double>(), 1e-9) << what;
        EXPECT_NEAR(crop.centre().y(), cj["center"][1].get<double>(), 1e-9) << what;
        EXPECT_NEAR(crop.side(), cj["side"].get<double>(), 1e-9) << what;
        const cv::Matx23d A = crop.affine();
        for (int r = 0; r < 2; ++r)
          for (int k = 0; k < 3; ++k)
            EXPECT_NEAR(A(r, k), cj["affine"][r][k].get<double>(), 1e-9) << what;
        cv::Mat rays;
        tp::cropRays(cam, crop, stride, Eigen::Matrix3d::Identity(), rays);
        expectRays(rays, c["tokens"], cj["rays_world"], what + " world");
        tp::cropRays(cam, crop, stride, M, rays);
        expectRays(rays, c["tokens"], cj["rays_pair"], what + " pair");
        cv::Mat mirrored;
        tp::mirrorTokenRays(rays, size / stride, mirrored);
        expectRays(mirrored, c["tokens"], cj["rays_pair_mirrored"], what + " pair mirrored");
      }
      for (size_t i = 0; i < view["world_points"].size(); ++i) {
        const Eigen::Vector3d X = vec3(view["world_points"][i]);
        const Eigen::Vector2d uv = cam.project(X), pin = cam.projectPinhole(X);
        EXPECT_NEAR(uv.x(), view["projected"][i][0].get<double>(), 1e-9) << where;
        EXPECT_NEAR(uv.y(), view["projected"][i][1].get<double>(), 1e-9) << where;
        EXPECT_NEAR(pin.x(), view["pinhole"][i][0].get<double>(), 1e-9) << where;
        EXPECT_NEAR(pin.y(), view["pinhole"][i][1].get<double>(), 1e-9) << where;
        const Eigen::Vector2d d(view["distorted_pixels"][i][0].get<double>(),
                                view["distorted_pixels"][i][1].get<double>());
        const Eigen::Vector2d u = cam.undistortPixel(d);
        EXPECT_NEAR(u.x(), view["undistorted"][i][0].get<double>(), 1e-6) << where;
        EXPECT_NEAR(u.y(), view["undistorted"][i][1].get<double>(), 1e-6) << where;
      }
    }
  }
}

TEST(Parity, HeatmapDecodingMatchesTheSharedFixture) {
  const nlohmann::json h = fixture()["heatmaps"];
  std::vector<float> maps;
  for (const auto& m : h["maps"])
    for (const auto& row : m)
      for (const auto& v : row) maps.push_back(v.get<float>());
  const int channels = static_cast<int>(h["maps"].size());
  const int height = static_cast<int>(h["maps"][0].size());
  const int width = static_cast<int>(h["maps"][0][0].size());
  const tp::Crop crop(Eigen::Vector2d(h["center"][0].get<double>(), h["center"][1].get<double>()),
                      h["side"].get<double>(), 128);
  const std::vector<int> channel_map = h["channels"].get<std::vector<int>>();
  const double blur = h["subpixel_blur_sigma"].get<double>();
  for (const std::string decoding : {"official", "subpixel", "subpixel_blur"}) {
    const auto joints =
        tp::decodeHeatmaps(maps.data(), channels, height, width, crop, channel_map,
                           decoding != "official", decoding == "subpixel_blur" ? blur : 0.0);
    const nlohmann::json& want = h[decoding];
    ASSERT_EQ(joints.size(), want["joints"].size());
    for (size_t j = 0; j < joints.size(); ++j) {
      const double confidence = want["confidence"][j].get<double>();
      EXPECT_NEAR(joints[j].confidence, confidence, 1e-7) << decoding << " joint " << j;
      EXPECT_EQ(joints[j].valid, confidence > 0) << decoding << " joint " << j;
      if (!joints[j].valid) continue;  // the languages place invalid joints differently
      EXPECT_NEAR(joints[j].x, want["joints"][j][0].get<double>(), 1e-9) << decoding << " " << j;
      EXPECT_NEAR(joints[j].y, want["joints"][j][1].get<double>(), 1e-9) << decoding << " " << j;
    }
  }
}

TEST(Parity, FlipTestChannelTableMatchesTheSharedFixture) {
  const std::vector<int> want = fixture()["union_mirror"].get<std::vector<int>>();
  const auto& mirror = tp::unionMirror();
  EXPECT_EQ(std::vector<int>(mirror.begin(), mirror.end()), want);
}
