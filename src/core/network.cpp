// LibTorch runner of the exported TransFusion model (see network.h).
#include "transfusion_pose/network.h"

#include <ATen/Parallel.h>
#include <torch/script.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <fstream>
#include <mutex>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "transfusion_pose/skeleton.h"

namespace transfusion_pose {
namespace {

constexpr int kSupportedFormatVersion = 1;
constexpr const char* kMetadataFile = "metadata.json";
constexpr int kMaxImageSize = 1024;  // px: the paper's models are 256, ours 128
constexpr int kMaxChannels = 256;

double msSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
      .count();
}

std::string firstLine(const std::string& text) {
  const auto end = text.find('\n');
  return end == std::string::npos ? text : text.substr(0, end);
}

[[noreturn]] void metadataError(const std::string& source, const std::string& key,
                                const std::string& what) {
  throw std::runtime_error(source + ": metadata.json key '" + key + "': " + what);
}

const nlohmann::json& requireKey(const nlohmann::json& root, const std::string& key,
                                 const std::string& source) {
  auto it = root.find(key);
  if (it == root.end()) metadataError(source, key, "missing");
  return *it;
}

int requireInt(const nlohmann::json& root, const std::string& key, const std::string& source) {
  const auto& value = requireKey(root, key, source);
  if (!value.is_number_integer()) metadataError(source, key, "expected an integer");
  return value.get<int>();
}

std::string requireString(const nlohmann::json& root, const std::string& key,
                          const std::string& source) {
  const auto& value = requireKey(root, key, source);
  if (!value.is_string()) metadataError(source, key, "expected a string");
  return value.get<std::string>();
}

std::array<float, 3> requireTriple(const nlohmann::json& root, const std::string& key,
                                   const std::string& source) {
  const auto& value = requireKey(root, key, source);
  if (!value.is_array() || value.size() != 3) metadataError(source, key, "expected 3 numbers");
  std::array<float, 3> out{};
  for (size_t i = 0; i < 3; ++i) {
    if (!value[i].is_number()) metadataError(source, key, "expected 3 numbers");
    out[i] = value[i].get<float>();
  }
  return out;
}

// Sets the intra-op pool size; the inter-op pool can only be sized once per process (LibTorch
// throws on a second call or after it started), so that part is guarded.
void configureThreads(int threads) {
  static std::once_flag interop_once;
  std::call_once(interop_once, [] {
    try {
      at::set_num_interop_threads(1);
    } catch (const std::exception&) {
      // Already started by someone else in this process: keep its setting.
    }
  });
  at::set_num_threads(threads);
}

}  // namespace

Bf16Support bf16Support() {
  std::ifstream cpuinfo("/proc/cpuinfo");
  std::string line;
  while (std::getline(cpuinfo, line)) {
    if (line.rfind("flags", 0) != 0) continue;
    std::istringstream words(line.substr(line.find(':') + 1));
    bool amx = false, avx512 = false;
    for (std::string w; words >> w;) {
      amx |= w == "amx_bf16";
      avx512 |= w == "avx512_bf16";
    }
    if (amx) return {true, "AMX-BF16"};
    if (avx512) return {true, "AVX512-BF16"};
    break;
  }
  return {false,
          "this CPU has neither AMX-BF16 nor AVX512-BF16 (bf16 is emulated, slower than fp32)"};
}

Precision parsePrecision(const std::string& name) {
  if (name == "fp32") return Precision::kFloat32;
  if (name == "bf16") return Precision::kBFloat16;
  if (name == "auto") return bf16Support().native ? Precision::kBFloat16 : Precision::kFloat32;
  throw std::invalid_argument("precision: expected fp32, bf16 or auto, got '" + name + "'");
}

const char* precisionName(Precision precision) {
  return precision == Precision::kBFloat16 ? "bf16" : "fp32";
}

NetworkMetadata parseNetworkMetadata(const std::string& json, const std::string& source) {
  nlohmann::json root;
  try {
    root = nlohmann::json::parse(json);
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(source + ": metadata.json is not valid JSON: " + e.what());
  }
  if (!root.is_object()) throw std::runtime_error(source + ": metadata.json is not a JSON object");
  NetworkMetadata m;
  m.format_version = requireInt(root, "format_version", source);
  if (m.format_version != kSupportedFormatVersion) {
    metadataError(source, "format_version",
                  "unknown version " + std::to_string(m.format_version) + " (this runner reads " +
                      std::to_string(kSupportedFormatVersion) + ")");
  }
  m.image_size = requireInt(root, "image_size", source);
  m.token_stride = requireInt(root, "token_stride", source);
  m.heatmap_stride = requireInt(root, "heatmap_stride", source);
  m.channels = requireInt(root, "channels", source);
  if (m.token_stride <= 0) metadataError(source, "token_stride", "must be positive");
  if (m.heatmap_stride <= 0) metadataError(source, "heatmap_stride", "must be positive");
  if (m.image_size <= 0 || m.image_size % m.token_stride != 0 || m.image_size % m.heatmap_stride) {
    metadataError(source, "image_size",
                  "must be a positive multiple of token_stride and heatmap_stride, got " +
                      std::to_string(m.image_size));
  }
  if (m.channels <= 0) metadataError(source, "channels", "must be positive");
  // Before anything is allocated from them: a corrupt size must not become a 100 GB buffer.
  if (m.image_size > kMaxImageSize) {
    metadataError(source, "image_size",
                  std::to_string(m.image_size) + " is beyond the " + std::to_string(kMaxImageSize) +
                      " px this runner accepts");
  }
  if (m.channels > kMaxChannels) {
    metadataError(source, "channels",
                  std::to_string(m.channels) + " is beyond " + std::to_string(kMaxChannels));
  }

  const auto& mapping = requireKey(root, "union_to_h36m", source);
  if (!mapping.is_array() || mapping.empty())
    metadataError(source, "union_to_h36m", "expected a list");
  for (const auto& c : mapping) {
    if (!c.is_number_integer() || c.get<int>() < 0 || c.get<int>() >= m.channels) {
      metadataError(source, "union_to_h36m",
                    "channel indices must lie in [0, " + std::to_string(m.channels) + ")");
    }
    m.union_to_h36m.push_back(c.get<int>());
  }
  const auto& names = requireKey(root, "joint_names", source);
  if (!names.is_array()) metadataError(source, "joint_names", "expected a list of strings");
  for (const auto& n : names) {
    if (!n.is_string()) metadataError(source, "joint_names", "expected a list of strings");
    m.joint_names.push_back(n.get<std::string>());
  }
  if (m.joint_names.size() != m.union_to_h36m.size()) {
    metadataError(source, "joint_names",
                  "has " + std::to_string(m.joint_names.size()) + " names for " +
                      std::to_string(m.union_to_h36m.size()) + " union_to_h36m entries");
  }
  // The outputs are the H36M skeleton: the same joints in the same order.
  if (m.union_to_h36m.size() != static_cast<size_t>(kNumJoints)) {
    metadataError(source, "union_to_h36m",
                  "maps " + std::to_string(m.union_to_h36m.size()) + " joints, the skeleton has " +
                      std::to_string(kNumJoints));
  }
  for (int j = 0; j < kNumJoints; ++j)
    if (m.joint_names[j] != jointNames()[j])
      metadataError(source, "joint_names",
                    "joint " + std::to_string(j) + " is '" + m.joint_names[j] +
                        "', the skeleton's is '" + jointNames()[j] + "'");
  m.color_order = requireString(root, "color_order", source);
  if (m.color_order != "BGR") {
    metadataError(source, "color_order", "only BGR models are supported, got " + m.color_order);
  }
  m.gpe_frame = requireString(root, "gpe_frame", source);
  if (m.gpe_frame != "world" && m.gpe_frame != "pair" && m.gpe_frame != "none") {
    metadataError(source, "gpe_frame", "expected world, pair or none, got " + m.gpe_frame);
  }
  const auto& fusion = requireKey(root, "fusion", source);
  if (!fusion.is_boolean()) metadataError(source, "fusion", "expected true or false");
  m.fusion = fusion.get<bool>();
  m.mean = requireTriple(root, "mean", source);
  m.std = requireTriple(root, "std", source);
  for (float s : m.std) {
    if (!(s > 0.f)) metadataError(source, "std", "entries must be positive");
  }
  auto provenance = root.find("provenance");
  m.provenance_json = provenance == root.end() ? "{}" : provenance->dump();
  return m;
}

struct Network::Impl {
  std::string path;
  NetworkMetadata metadata;
  torch::jit::Module module;
  at::Tensor images;  // [2,3,S,S] float32, reused: no allocation per call
  at::Tensor rays;    // [2,L,3] float32
  // Per channel lookup (p/255 - mean)/std, computed with the same float32 ops as the Python
  // preprocessing (ToTensor + Normalize), so inputs match bit for bit.
  std::array<std::array<float, 256>, 3> normalise_lut{};
  StageTimes times;
  bool bf16 = false;

  // float32 in and out; in bf16 the inputs are cast on the way in, the heatmaps on the way out.
  at::Tensor forward() {
    c10::InferenceMode guard;
    if (!bf16) return module.forward({images, rays}).toTensor();
    at::Tensor out = module.forward({images.to(at::kBFloat16), rays.to(at::kBFloat16)}).toTensor();
    return out.scalar_type() == at::kBFloat16 ? out.to(at::kFloat) : out;
  }

  void checkOutput(const at::Tensor& out) const {
    const int hm = metadata.heatmapSize();
    if (out.dim() != 4 || out.size(0) != 2 || out.size(1) != metadata.channels ||
        out.size(2) != hm || out.size(3) != hm || out.scalar_type() != at::kFloat) {
      std::ostringstream msg;
      msg << path << ": model output " << out.sizes() << " " << out.scalar_type()
          << " does not match the metadata (expected [2, " << metadata.channels << ", " << hm
          << ", " << hm << "] float)";
      throw std::runtime_error(msg.str());
    }
  }
};

Network::Network(const std::string& model_path) : Network(model_path, Options()) {}

Network::Network(const std::string& model_path, const Options& options)
    : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  d.path = model_path;
  if (options.threads <= 0) {
    throw std::runtime_error(model_path + ": Network options.threads must be positive");
  }
  if (!std::ifstream(model_path, std::ios::binary).good()) {
    throw std::runtime_error(model_path + ": model file does not exist or is not readable");
  }
  configureThreads(options.threads);
  torch::jit::ExtraFilesMap extra{{kMetadataFile, ""}};
  try {
    d.module = torch::jit::load(model_path, torch::kCPU, extra);
  } catch (const std::exception& e) {
    throw std::runtime_error(
        model_path + ": not a loadable TorchScript archive (corrupt?): " + firstLine(e.what()));
  }
  if (extra[kMetadataFile].empty()) {
    throw std::runtime_error(model_path +
                             ": archive has no metadata.json "
                             "(export it with scripts/export_model.py)");
  }
  d.metadata = parseNetworkMetadata(extra[kMetadataFile], model_path);
  const NetworkMetadata& m = d.metadata;
  for (int c = 0; c < 3; ++c) {
    for (int p = 0; p < 256; ++p) {
      d.normalise_lut[c][p] = (static_cast<float>(p) / 255.0f - m.mean[c]) / m.std[c];
    }
  }
  d.module.eval();
  if (options.precision == Precision::kBFloat16) {
    // Every parameter and buffer to bf16 before freezing, so oneDNN gets bf16 weights. The fast
    // graph has no ConvTranspose2d (phase convolutions), which is wrong in bf16 in torch 1.13.
    d.module.to(at::kBFloat16);
    d.bf16 = true;
  }
  if (options.optimize_for_inference) {
    try {
      d.module = torch::jit::optimize_for_inference(d.module);
    } catch (const std::exception& e) {
      throw std::runtime_error(model_path +
                               ": optimize_for_inference failed: " + firstLine(e.what()));
    }
  }
  d.images = torch::zeros({2, 3, m.image_size, m.image_size}, torch::kFloat32);
  d.rays = torch::zeros({2, m.tokensPerView(), 3}, torch::kFloat32);
  d.rays.select(2, 2).fill_(1.0f);  // valid unit rays for the warm-up runs
  // At least one run: it checks the graph against the metadata (input and output shapes).
  const int runs = std::max(1, options.warmup_runs);
  for (int i = 0; i < runs; ++i) {
    at::Tensor out;
    try {
      out = d.forward();
    } catch (const std::exception& e) {
      throw std::runtime_error(model_path + ": forward with metadata input shapes [2, 3, " +
                               std::to_string(m.image_size) + ", " + std::to_string(m.image_size) +
                               "] / [2, " + std::to_string(m.tokensPerView()) +
                               ", 3] failed (shape mismatch?): " + firstLine(e.what()));
    }
    d.checkOutput(out);
  }
}

Network::~Network() = default;

const NetworkMetadata& Network::metadata() const { return impl_->metadata; }

const Network::StageTimes& Network::lastStageTimes() const { return impl_->times; }

void Network::run(const std::array<cv::Mat, 2>& crops, const std::array<cv::Mat, 2>& rays,
                  std::array<std::vector<float>, 2>& heatmaps) {
  Impl& d = *impl_;
  const NetworkMetadata& m = d.metadata;
  const int size = m.image_size;
  const int tokens = m.tokensPerView();
  for (int v = 0; v < 2; ++v) {
    const cv::Mat& crop = crops[v];
    if (crop.type() != CV_8UC3 || crop.rows != size || crop.cols != size) {
      throw std::invalid_argument(
          "Network::run: crops[" + std::to_string(v) + "] must be CV_8UC3 " + std::to_string(size) +
          "x" + std::to_string(size) + ", got type " + std::to_string(crop.type()) + " " +
          std::to_string(crop.cols) + "x" + std::to_string(crop.rows));
    }
    if (rays[v].type() != CV_32FC1 || rays[v].rows != tokens || rays[v].cols != 3) {
      throw std::invalid_argument(
          "Network::run: rays[" + std::to_string(v) + "] must be CV_32FC1 " +
          std::to_string(tokens) + "x3, got type " + std::to_string(rays[v].type()) + " " +
          std::to_string(rays[v].rows) + "x" + std::to_string(rays[v].cols));
    }
  }

  const auto t0 = std::chrono::steady_clock::now();
  float* img = d.images.data_ptr<float>();
  const size_t plane = static_cast<size_t>(size) * size;
  for (int v = 0; v < 2; ++v) {
    float* out_b = img + (static_cast<size_t>(v) * 3 + 0) * plane;
    float* out_g = out_b + plane;
    float* out_r = out_g + plane;
    const auto& lut_b = d.normalise_lut[0];
    const auto& lut_g = d.normalise_lut[1];
    const auto& lut_r = d.normalise_lut[2];
    for (int y = 0; y < size; ++y) {
      const uint8_t* px = crops[v].ptr<uint8_t>(y);
      const size_t row = static_cast<size_t>(y) * size;
      for (int x = 0; x < size; ++x, px += 3) {
        out_b[row + x] = lut_b[px[0]];
        out_g[row + x] = lut_g[px[1]];
        out_r[row + x] = lut_r[px[2]];
      }
    }
    float* ray_out = d.rays.data_ptr<float>() + static_cast<size_t>(v) * tokens * 3;
    for (int t = 0; t < tokens; ++t)
      std::memcpy(ray_out + 3 * t, rays[v].ptr<float>(t), 3 * sizeof(float));
  }
  d.times.normalise_ms = msSince(t0);

  const auto t1 = std::chrono::steady_clock::now();
  at::Tensor out = d.forward();
  d.checkOutput(out);
  out = out.contiguous();
  const size_t per_view = static_cast<size_t>(m.channels) * m.heatmapSize() * m.heatmapSize();
  const float* src = out.data_ptr<float>();
  for (int v = 0; v < 2; ++v) {
    heatmaps[v].resize(per_view);
    std::memcpy(heatmaps[v].data(), src + v * per_view, per_view * sizeof(float));
  }
  d.times.inference_ms = msSince(t1);
}

}  // namespace transfusion_pose
