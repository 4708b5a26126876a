// Parity of the C++ runner with PyTorch eager on a seeded small model, plus load errors.
// The fixture (export + inputs + eager heatmaps, both graphs) is generated at build time by
// `python3 -m transfusion_pose.benchmark_eager --write-fixture` into build/test_fixtures/network
// (CMakeLists.txt), so the test itself runs no Python.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "raw_floats.h"
#include "transfusion_pose/network.h"

namespace fs = std::filesystem;
using transfusion_pose::Network;
using transfusion_pose::NetworkMetadata;
using transfusion_pose::parseNetworkMetadata;

namespace {

constexpr int kImageSize = 64;

size_t argmaxOf(const float* begin, size_t n) {
  return static_cast<size_t>(std::max_element(begin, begin + n) - begin);  // first maximum
}

std::string validMetadataJson() {
  return R"({"format_version": 1, "image_size": 64, "token_stride": 8, "heatmap_stride": 4,
             "channels": 20, "union_to_h36m": [0,1,2,3,4,5,6,7,9,11,12,14,15,16,17,18,19],
             "joint_names": ["root","rhip","rkne","rank","lhip","lkne","lank","belly","neck",
                             "nose","head","lsho","lelb","lwri","rsho","relb","rwri"],
             "color_order": "BGR", "mean": [0.485,0.456,0.406], "std": [0.229,0.224,0.225],
             "gpe_frame": "world", "fusion": true, "config": {}, "provenance": {"source": "test"}})";
}

class NetworkParity : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    // Scratch files of the tests (a garbage model), apart from the fixture.
    dir_ = fs::temp_directory_path() / ("tp_network_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    // Both exported graphs: the oneDNN-rewritten default and the model's own forward
    // (--image-size 64 = kImageSize, --seed 3).
    fixtures_ = fs::path(TRANSFUSION_POSE_TEST_FIXTURES) / "network";
    fixture_rc_ = 0;
    for (const char* graph : {"fast", "reference"})
      if (!fs::exists(fixtures_ / graph / "fixture.json")) fixture_rc_ = 1;
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  void SetUp() override {
    ASSERT_EQ(fixture_rc_, 0) << "no fixture in " << fixtures_ << " (make tests writes it)";
  }

  // Runs the C++ network on the fixture inputs and compares with the eager heatmaps.
  void expectParity(const std::string& graph, const Network::Options& options) {
    const fs::path dir = fixtures_ / graph;
    Network net((dir / "model.pt").string(), options);
    const NetworkMetadata& m = net.metadata();
    ASSERT_EQ(m.image_size, kImageSize);
    ASSERT_EQ(m.channels, 20);
    ASSERT_EQ(m.tokensPerView(), 64);
    ASSERT_EQ(m.heatmapSize(), 16);
    EXPECT_EQ(m.gpe_frame, "world");
    EXPECT_TRUE(m.fusion);
    EXPECT_EQ(m.joint_names.size(), 17u);
    EXPECT_EQ(m.union_to_h36m[8], 9);
    EXPECT_FLOAT_EQ(m.mean[0], 0.485f);
    EXPECT_NE(m.provenance_json.find("parity fixture"), std::string::npos);

    std::array<cv::Mat, 2> crops, rays;
    const std::vector<float> ray_data = transfusion_pose::readRawFloats(dir / "rays.bin");
    ASSERT_EQ(ray_data.size(), 2u * 64 * 3);
    for (int v = 0; v < 2; ++v) {
      crops[v] =
          cv::imread((dir / ("crop" + std::to_string(v) + ".png")).string(), cv::IMREAD_COLOR);
      ASSERT_FALSE(crops[v].empty());
      rays[v] = cv::Mat(64, 3, CV_32FC1, const_cast<float*>(ray_data.data()) + v * 64 * 3).clone();
    }
    const std::vector<float> eager = transfusion_pose::readRawFloats(dir / "eager_heatmaps.bin");
    const size_t per_view = 20u * 16 * 16;
    ASSERT_EQ(eager.size(), 2 * per_view);

    std::array<std::vector<float>, 2> heatmaps;
    for (int repeat = 0; repeat < 2; ++repeat) {  // second call reuses all buffers
      net.run(crops, rays, heatmaps);
      double max_diff = 0.0, max_abs = 0.0;
      for (int v = 0; v < 2; ++v) {
        ASSERT_EQ(heatmaps[v].size(), per_view);
        for (size_t i = 0; i < per_view; ++i) {
          max_diff =
              std::max(max_diff, std::fabs(double(heatmaps[v][i]) - eager[v * per_view + i]));
          max_abs = std::max(max_abs, std::fabs(double(eager[v * per_view + i])));
        }
        for (int c = 0; c < 20; ++c) {
          const size_t off = c * 256u;
          EXPECT_EQ(argmaxOf(heatmaps[v].data() + off, 256),
                    argmaxOf(eager.data() + v * per_view + off, 256))
              << "view " << v << " channel " << c;
        }
      }
      EXPECT_LE(max_diff, 1e-4) << "max abs diff vs eager";
      std::cout << "[ parity   ] graph " << graph << ", optimize_for_inference "
                << options.optimize_for_inference << ": max abs diff " << max_diff
                << " (heatmap |max| " << max_abs << ")\n";
      EXPECT_GT(max_abs, 0.1) << "fixture heatmaps are degenerate";
      EXPECT_GE(net.lastStageTimes().inference_ms, 0.0);
      EXPECT_GE(net.lastStageTimes().normalise_ms, 0.0);
    }
  }

  static fs::path dir_, fixtures_;
  static int fixture_rc_;
};

fs::path NetworkParity::dir_, NetworkParity::fixtures_;
int NetworkParity::fixture_rc_ = -1;

TEST_F(NetworkParity, FastGraphMatchesEagerWithOptimizeForInference) {
  Network::Options options;
  options.threads = 2;
  options.warmup_runs = 2;
  expectParity("fast", options);
}

TEST_F(NetworkParity, FastGraphMatchesEagerWithoutOptimization) {
  Network::Options options;
  options.optimize_for_inference = false;
  options.warmup_runs = 1;
  expectParity("fast", options);
}

TEST_F(NetworkParity, ReferenceGraphMatchesEager) {
  Network::Options options;
  options.threads = 1;
  options.warmup_runs = 1;
  expectParity("reference", options);
}

// bf16 casts every weight and activation: not the exact path, but close to it. It runs on any
// CPU (emulated where there are no AMX / AVX512-BF16 units), so the maths is tested everywhere.
TEST_F(NetworkParity, Bf16IsCloseToEagerFp32) {
  Network::Options options;
  options.precision = transfusion_pose::Precision::kBFloat16;
  options.warmup_runs = 1;
  const fs::path dir = fixtures_ / "fast";
  Network net((dir / "model.pt").string(), options);
  std::array<cv::Mat, 2> crops, rays;
  const std::vector<float> ray_data = transfusion_pose::readRawFloats(dir / "rays.bin");
  for (int v = 0; v < 2; ++v) {
    crops[v] = cv::imread((dir / ("crop" + std::to_string(v) + ".png")).string(), cv::IMREAD_COLOR);
    rays[v] = cv::Mat(64, 3, CV_32FC1, const_cast<float*>(ray_data.data()) + v * 64 * 3).clone();
  }
  const std::vector<float> eager = transfusion_pose::readRawFloats(dir / "eager_heatmaps.bin");
  std::array<std::vector<float>, 2> heatmaps;
  net.run(crops, rays, heatmaps);
  double max_diff = 0.0, max_abs = 0.0;
  const size_t per_view = 20u * 16 * 16;
  for (int v = 0; v < 2; ++v) {
    ASSERT_EQ(heatmaps[v].size(), per_view);  // float32 at the interface, full 16x16 size
    for (size_t i = 0; i < per_view; ++i) {
      max_diff = std::max(max_diff, std::fabs(double(heatmaps[v][i]) - eager[v * per_view + i]));
      max_abs = std::max(max_abs, std::fabs(double(eager[v * per_view + i])));
    }
  }
  std::cout << "[ parity   ] bf16 vs eager fp32: max abs diff " << max_diff << " (|max| " << max_abs
            << ")\n";
  EXPECT_GT(max_diff, 0.0);  // it really ran in bf16
  EXPECT_LE(max_diff, 0.05 * max_abs);
}

TEST(NetworkPrecision, ParsesNamesAndReportsTheCpu) {
  using transfusion_pose::parsePrecision;
  using transfusion_pose::Precision;
  EXPECT_EQ(parsePrecision("fp32"), Precision::kFloat32);
  EXPECT_EQ(parsePrecision("bf16"), Precision::kBFloat16);
  const auto support = transfusion_pose::bf16Support();
  EXPECT_EQ(parsePrecision("auto"), support.native ? Precision::kBFloat16 : Precision::kFloat32);
  EXPECT_FALSE(support.detail.empty());
  EXPECT_THROW(parsePrecision("fp16"), std::invalid_argument);
  EXPECT_STREQ(transfusion_pose::precisionName(Precision::kBFloat16), "bf16");
  EXPECT_EQ(Network::Options().precision, Precision::kFloat32);  // the exact path by default
}

TEST_F(NetworkParity, RejectsWrongInputs) {
  Network::Options options;
  options.warmup_runs = 1;
  Network net((fixtures_ / "fast" / "model.pt").string(), options);
  std::array<cv::Mat, 2> crops{cv::Mat(64, 64, CV_8UC3, cv::Scalar(1, 2, 3)),
                               cv::Mat(32, 64, CV_8UC3, cv::Scalar(1, 2, 3))};
  std::array<cv::Mat, 2> rays{cv::Mat(64, 3, CV_32FC1, cv::Scalar(0.577f)),
                              cv::Mat(64, 3, CV_32FC1, cv::Scalar(0.577f))};
  std::array<std::vector<float>, 2> heatmaps;
  EXPECT_THROW(net.run(crops, rays, heatmaps), std::invalid_argument);
  crops[1] = crops[0].clone();
  rays[0] = cv::Mat(63, 3, CV_32FC1, cv::Scalar(0.577f));
  EXPECT_THROW(net.run(crops, rays, heatmaps), std::invalid_argument);
}

TEST_F(NetworkParity, BadModelFilesNameThePath) {
  const std::string missing = (dir_ / "does_not_exist.pt").string();
  const std::string garbage = (dir_ / "garbage.pt").string();
  {
    std::ofstream out(garbage, std::ios::binary);
    out << "this is not a zip archive at all";
  }
  for (const std::string& path : {missing, garbage}) {
    try {
      Network net(path);
      FAIL() << "expected an exception for " << path;
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    }
  }
}

TEST(NetworkMetadata, ParsesValidJson) {
  const NetworkMetadata m = parseNetworkMetadata(validMetadataJson(), "test.json");
  EXPECT_EQ(m.format_version, 1);
  EXPECT_EQ(m.tokensPerSide(), 8);
  EXPECT_EQ(m.tokensPerView(), 64);
  EXPECT_EQ(m.heatmapSize(), 16);
  EXPECT_EQ(m.union_to_h36m.size(), 17u);
  EXPECT_EQ(m.joint_names[16], "rwri");
  EXPECT_EQ(m.color_order, "BGR");
  EXPECT_FLOAT_EQ(m.std[2], 0.225f);
  EXPECT_NE(m.provenance_json.find("test"), std::string::npos);
}

TEST(NetworkMetadata, ErrorsNameSourceAndKey) {
  struct Case {
    std::string from, to, key;
  };
  const std::vector<Case> cases = {
      {R"("format_version": 1)", R"("format_version": 2)", "format_version"},
      {R"("image_size": 64)", R"("image_size": 60)", "image_size"},
      {R"("channels": 20)", R"("channels": 10)", "union_to_h36m"},
      {R"("color_order": "BGR")", R"("color_order": "RGB")", "color_order"},
      {R"("gpe_frame": "world")", R"("gpe_frame": "camera")", "gpe_frame"},
      {R"("fusion": true,)", "", "fusion"},
      {R"("std": [0.229,0.224,0.225])", R"("std": [0.229,0.224])", "std"},
      // Sizes are checked before anything is allocated from them.
      {R"("image_size": 64)", R"("image_size": 65536)", "image_size"},
      {R"("channels": 20)", R"("channels": 100000)", "channels"},
      // The skeleton's joints, in its order.
      {R"("union_to_h36m": [0,1,2,3,4,5,6,7,9,11,12,14,15,16,17,18,19])",
       R"("union_to_h36m": [0,1,2,3,4])", "union_to_h36m"},
      {R"(["root","rhip")", R"(["root","lhip")", "joint_names"},
  };
  for (const Case& c : cases) {
    std::string json = validMetadataJson();
    const auto pos = json.find(c.from);
    ASSERT_NE(pos, std::string::npos) << c.from;
    json.replace(pos, c.from.size(), c.to);
    try {
      parseNetworkMetadata(json, "model_x.pt");
      FAIL() << "expected an error for key " << c.key;
    } catch (const std::runtime_error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("model_x.pt"), std::string::npos) << what;
      EXPECT_NE(what.find(c.key), std::string::npos) << what;
    }
  }
  EXPECT_THROW(parseNetworkMetadata("{not json", "bad.json"), std::runtime_error);
}

}  // namespace
