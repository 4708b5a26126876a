// TransFusion network runner: loads the TorchScript export (scripts/export_model.py,
// scripts/convert_checkpoint.py) with its metadata.json and runs one pair of views.
// Deliberately free of torch headers (pimpl): including this costs nothing at compile time.
#pragma once

#include <array>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace transfusion_pose {

// The exported archive's metadata.json (format_version 1).
struct NetworkMetadata {
  int format_version = 0, image_size = 0, token_stride = 8, heatmap_stride = 4, channels = 0;
  std::vector<int> union_to_h36m;
  std::vector<std::string> joint_names;
  std::string color_order, gpe_frame;
  bool fusion = true;
  std::array<float, 3> mean{}, std{};
  std::string provenance_json;
  int tokensPerSide() const { return token_stride > 0 ? image_size / token_stride : 0; }
  int tokensPerView() const { return tokensPerSide() * tokensPerSide(); }
  int heatmapSize() const { return heatmap_stride > 0 ? image_size / heatmap_stride : 0; }
};

// Parses and validates metadata.json; throws std::runtime_error naming `source` and the key.
NetworkMetadata parseNetworkMetadata(const std::string& json, const std::string& source);

// Compute precision of the network. bf16 casts every weight and activation to bfloat16 (oneDNN
// runs it on AMX / AVX512-BF16 units); the inputs and the heatmaps stay float32 at the interface.
enum class Precision { kFloat32, kBFloat16 };

// Whether this CPU computes bf16 natively ("AMX-BF16", "AVX512-BF16") or would emulate it.
struct Bf16Support {
  bool native = false;
  std::string detail;
};
Bf16Support bf16Support();

// "fp32" | "bf16" | "auto" (bf16 where bf16Support().native) -> Precision; throws
// std::invalid_argument naming the value otherwise.
Precision parsePrecision(const std::string& name);
const char* precisionName(Precision precision);

class Network {
 public:
  struct Options {
    int threads = 2;
    Precision precision = Precision::kFloat32;  // the exact path (official parity)
    int warmup_runs = 3;  // the first TorchScript runs profile and allocate: 3-8x slower
    bool optimize_for_inference = true;  // freeze + oneDNN convs + BN folding, after loading
  };

  // Throws std::runtime_error naming the file: missing, corrupt, unknown version, shape mismatch.
  // (Two overloads rather than `= Options()`: GCC rejects a default argument built from a nested
  // struct with member initialisers inside the enclosing class.)
  explicit Network(const std::string& model_path);
  Network(const std::string& model_path, const Options& options);
  ~Network();
  Network(const Network&) = delete;
  Network& operator=(const Network&) = delete;

  const NetworkMetadata& metadata() const;

  // crops: two BGR CV_8UC3 images, image_size x image_size; rays: two CV_32FC1 tokensPerView x 3
  // (unit dirs in the gpe frame). heatmaps: resized to 2 views x channels*hm*hm floats,
  // row-major [channel][y][x]; buffers reused between calls. Throws std::invalid_argument on
  // wrong input types or sizes.
  void run(const std::array<cv::Mat, 2>& crops, const std::array<cv::Mat, 2>& rays,
           std::array<std::vector<float>, 2>& heatmaps);

  struct StageTimes {
    double normalise_ms = 0, inference_ms = 0;
  };
  const StageTimes& lastStageTimes() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace transfusion_pose
