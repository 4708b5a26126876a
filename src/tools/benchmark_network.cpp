// benchmark_network: per-stage timing of one two-view TransFusion inference in C++ (crop,
// normalise, rays, inference, decode), against PyTorch eager on the same weights and inputs.
//
//   benchmark_network --model M.pt [--runs 10] [--threads 2] [--warmup 3] [--python
//   /usr/bin/python3] [--precision auto|fp32|bf16] [--image-size N]
//                     [--no-optimize] [--skip-eager] [--keep-inputs]
//
// The eager baselines are `python3 -m transfusion_pose.benchmark_eager` in child processes (fp32
// with a correctly chosen OpenBLAS kernel, then bf16) with the same thread count and
// MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295 (the env equivalent of
// keepLargeAllocationsResident()), fed the crops and rays this run produced. --image-size times
// the model's architecture and weights at another crop size (exported by the same module). The
// last line is one JSON object (image_size, cpp_precision, cpp_ms, eager_fp32_ms, eager_bf16_ms,
// ratio_vs_eager_fp32, ratio_vs_eager_bf16, gflop_per_pair, cpp_gflops, blas_core).
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <string>
#include <vector>

#include "allocator.h"
#include "raw_floats.h"
#include "transfusion_pose/network.h"

namespace fs = std::filesystem;
using transfusion_pose::Network;
using transfusion_pose::NetworkMetadata;

namespace {

struct Args {
  std::string model;
  std::string python = "/usr/bin/python3";
  std::string precision = "auto";
  int image_size = 0;  // 0: the model's
  int runs = 10;
  int threads = 2;
  int warmup = 3;
  bool optimize = true;
  bool skip_eager = false;
  bool keep_inputs = false;
};

void usage(std::ostream& os) {
  os << "usage: benchmark_network --model M.pt [--runs 10] [--threads 2] [--warmup 3]\n"
        "                         [--python /usr/bin/python3] [--precision auto|fp32|bf16]\n"
        "                         [--image-size N] [--no-optimize] [--skip-eager] [--keep-inputs]\n"
        "Times crop+normalise, rays, inference and decode of one pair of views (median/min over\n"
        "--runs after --warmup) and compares with PyTorch eager fp32 and bf16 on the same weights\n"
        "and inputs. --precision: C++ network precision (auto: bf16 where the CPU has AMX-BF16 or\n"
        "AVX512-BF16, default). --image-size: the same architecture and weights at that crop "
        "size.\n"
        "The last line is one JSON object with the results.\n";
}

Args parseArgs(int argc, char** argv) {
  Args a;
  auto value = [&](int& i) -> std::string {
    if (i + 1 >= argc) {
      std::cerr << "benchmark_network: " << argv[i] << " needs a value\n";
      std::exit(2);
    }
    return argv[++i];
  };
  auto positive = [](const std::string& name, const std::string& text, int min) {
    try {
      const int v = std::stoi(text);
      if (v >= min) return v;
    } catch (const std::exception&) {
    }
    std::cerr << "benchmark_network: " << name << " expects an integer >= " << min << ", got '"
              << text << "'\n";
    std::exit(2);
  };
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      usage(std::cout);
      std::exit(0);
    } else if (arg == "--model") {
      a.model = value(i);
    } else if (arg == "--runs") {
      a.runs = positive(arg, value(i), 1);
    } else if (arg == "--threads") {
      a.threads = positive(arg, value(i), 1);
    } else if (arg == "--warmup") {
      a.warmup = positive(arg, value(i), 0);
    } else if (arg == "--python") {
      a.python = value(i);
    } else if (arg == "--precision") {
      a.precision = value(i);
    } else if (arg == "--image-size") {
      a.image_size = positive(arg, value(i), 8);
    } else if (arg == "--no-optimize") {
      a.optimize = false;
    } else if (arg == "--skip-eager") {
      a.skip_eager = true;
    } else if (arg == "--keep-inputs") {
      a.keep_inputs = true;
    } else {
      std::cerr << "benchmark_network: unknown argument '" << arg << "'\n";
      usage(std::cerr);
      std::exit(2);
    }
  }
  if (a.model.empty()) {
    std::cerr << "benchmark_network: --model is required\n";
    usage(std::cerr);
    std::exit(2);
  }
  return a;
}

double msSince(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t).count();
}

struct Summary {
  double median = 0, min = 0;
};

Summary summarise(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  Summary s;
  s.min = v.front();
  s.median = v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
  return s;
}

// A synthetic camera view: 1000x1000 BGR frame with structure and noise, pinhole K, and a crop
// box around the image centre (the real pipeline gets these from the rig and the crop policy).
struct SyntheticView {
  cv::Mat frame;
  cv::Matx33d K;
  cv::Matx33d R;  // world -> camera
  cv::Matx23d crop_affine, crop_inverse;
};

// Official get_affine_transform (rot 0): float32 point triples through cv::getAffineTransform.
cv::Matx23d cropAffine(double cx, double cy, double side, int size, bool inverse) {
  const float half_dst = size * 0.5f;
  cv::Point2f src[3] = {{float(cx), float(cy)}, {float(cx), float(cy - side * 0.5)}, {}};
  cv::Point2f dst[3] = {{half_dst, half_dst}, {half_dst, 0.f}, {}};
  src[2] = src[1] + cv::Point2f(-(src[0].y - src[1].y), src[0].x - src[1].x);
  dst[2] = dst[1] + cv::Point2f(-(dst[0].y - dst[1].y), dst[0].x - dst[1].x);
  cv::Mat m = inverse ? cv::getAffineTransform(dst, src) : cv::getAffineTransform(src, dst);
  return cv::Matx23d(m);
}

SyntheticView makeView(int index, int size) {
  SyntheticView v;
  std::mt19937 rng(1234 + index);
  std::normal_distribution<float> noise(0.f, 20.f);
  v.frame.create(1000, 1000, CV_8UC3);
  for (int y = 0; y < v.frame.rows; ++y) {
    auto* px = v.frame.ptr<cv::Vec3b>(y);
    for (int x = 0; x < v.frame.cols; ++x) {
      for (int c = 0; c < 3; ++c) {
        const float base = 127.f + 90.f * std::sin(0.013f * x * (c + 1) + 0.7f * index) *
                                       std::cos(0.009f * y * (3 - c));
        px[x][c] = cv::saturate_cast<uint8_t>(base + noise(rng));
      }
    }
  }
  v.K = cv::Matx33d(1150, 0, 500, 0, 1150, 490, 0, 0, 1);
  const double a = 0.3 * index;  // views rotated about the vertical axis
  v.R = cv::Matx33d(std::cos(a), 0, -std::sin(a), 0, 1, 0, std::sin(a), 0, std::cos(a));
  const double cx = 512.0 - 20 * index, cy = 470.0, side = 443.0;
  v.crop_affine = cropAffine(cx, cy, side, size, false);
  v.crop_inverse = cropAffine(cx, cy, side, size, true);
  return v;
}

// GPE rays (world frame): token centres stride*j + stride/2 - 0.5 -> original pixels -> K^-1 ->
// R^T.
void computeRays(const SyntheticView& v, int size, int stride, cv::Mat& out) {
  const int n = size / stride;
  out.create(n * n, 3, CV_32FC1);
  const cv::Matx33d Kinv = v.K.inv();
  const cv::Matx33d Rt = v.R.t();
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < n; ++c) {
      const double gx = stride * c + stride / 2.0 - 0.5, gy = stride * r + stride / 2.0 - 0.5;
      const cv::Vec3d uv(
          v.crop_inverse(0, 0) * gx + v.crop_inverse(0, 1) * gy + v.crop_inverse(0, 2),
          v.crop_inverse(1, 0) * gx + v.crop_inverse(1, 1) * gy + v.crop_inverse(1, 2), 1.0);
      cv::Vec3d d = Rt * (Kinv * uv);
      d /= cv::norm(d);
      float* row = out.ptr<float>(r * n + c);
      row[0] = float(d[0]), row[1] = float(d[1]), row[2] = float(d[2]);
    }
  }
}

// Official decoding: first argmax per selected channel, X = cx + (x - w/2) * side / w.
struct Decoded {
  std::vector<cv::Point2d> joints;
  std::vector<float> confidence;
};

void decode(const std::vector<float>& hm, const NetworkMetadata& m, const cv::Matx23d& inverse,
            Decoded& out) {
  const int h = m.heatmapSize();
  const double to_crop = double(m.image_size) / h;
  out.joints.resize(m.union_to_h36m.size());
  out.confidence.resize(m.union_to_h36m.size());
  for (size_t j = 0; j < m.union_to_h36m.size(); ++j) {
    const float* ch = hm.data() + static_cast<size_t>(m.union_to_h36m[j]) * h * h;
    const size_t idx = std::max_element(ch, ch + h * h) - ch;
    out.confidence[j] = ch[idx];
    const double x = to_crop * double(idx % h), y = to_crop * double(idx / h);
    out.joints[j] = ch[idx] > 0 ? cv::Point2d(inverse(0, 0) * x + inverse(0, 1) * y + inverse(0, 2),
                                              inverse(1, 0) * x + inverse(1, 1) * y + inverse(1, 2))
                                : cv::Point2d(0, 0);
  }
}

bool writeFloats(const fs::path& path, const std::array<cv::Mat, 2>& rays) {
  std::ofstream out(path, std::ios::binary);
  for (const cv::Mat& r : rays) {
    out.write(reinterpret_cast<const char*>(r.ptr<float>()),
              static_cast<std::streamsize>(r.total() * sizeof(float)));
  }
  return static_cast<bool>(out);
}

void printRow(const std::string& stage, const Summary& s) {
  std::printf("  %-16s median %9.3f ms   min %9.3f ms\n", stage.c_str(), s.median, s.min);
}

// The child-process environment and PYTHONPATH for `python3 -m transfusion_pose....`.
std::string pythonPrefix() {
  std::string pythonpath;
  const fs::path src_dir = fs::path(TRANSFUSION_POSE_SOURCE_DIR) / "src";
  if (fs::exists(src_dir / "transfusion_pose" / "benchmark_eager.py")) {
    const char* old = std::getenv("PYTHONPATH");
    pythonpath = "PYTHONPATH='" + src_dir.string() + (old ? std::string(":") + old : "") + "' ";
  }
  return pythonpath + "MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295 ";
}

// Eager timing of `model` on the inputs in `dir`, in one precision; empty JSON on failure.
nlohmann::json runEager(const Args& args, const std::string& model, const fs::path& dir,
                        const std::string& precision) {
  const fs::path report = dir / ("eager_" + precision + ".json");
  const std::string cmd =
      pythonPrefix() + "'" + args.python + "' -m transfusion_pose.benchmark_eager --model '" +
      model + "' --inputs '" + dir.string() + "' --threads " + std::to_string(args.threads) +
      " --runs " + std::to_string(args.runs) + " --warmup " + std::to_string(args.warmup) +
      " --precision " + precision + " --report '" + report.string() + "'";
  std::fflush(stdout);
  const int rc = std::system(cmd.c_str());
  nlohmann::json eager;
  std::ifstream report_in(report);
  if (rc != 0 || !report_in) {
    std::cerr << "benchmark_network: eager " << precision << " baseline failed (rc " << rc
              << "): " << cmd << "\n";
    return eager;
  }
  report_in >> eager;
  return eager;
}

struct Parity {
  double max_diff = 0, max_abs = 0;
  int argmax_changed = 0;
};

Parity compare(const std::array<std::vector<float>, 2>& heatmaps, const std::vector<float>& other,
               const NetworkMetadata& m) {
  Parity p;
  const size_t per_view = heatmaps[0].size();
  const size_t hw = static_cast<size_t>(m.heatmapSize()) * m.heatmapSize();
  for (int v = 0; v < 2; ++v) {
    for (size_t i = 0; i < per_view; ++i) {
      p.max_diff =
          std::max(p.max_diff, double(std::fabs(heatmaps[v][i] - other[v * per_view + i])));
      p.max_abs = std::max(p.max_abs, double(std::fabs(other[v * per_view + i])));
    }
    for (int c = 0; c < m.channels; ++c) {
      const float* a = heatmaps[v].data() + c * hw;
      const float* b = other.data() + v * per_view + c * hw;
      if (std::max_element(a, a + hw) - a != std::max_element(b, b + hw) - b) ++p.argmax_changed;
    }
  }
  return p;
}

}  // namespace

int main(int argc, char** argv) {
  transfusion_pose::keepLargeAllocationsResident();
  const Args args = parseArgs(argc, argv);
  char tmpl[] = "/tmp/benchmark_network_XXXXXX";
  if (!mkdtemp(tmpl)) {
    std::cerr << "benchmark_network: cannot create a temporary directory\n";
    return 1;
  }
  const fs::path dir(tmpl);
  const auto cleanup = [&] {
    std::error_code ec;
    if (!args.keep_inputs) fs::remove_all(dir, ec);
  };

  std::string model = args.model;
  if (args.image_size > 0) {
    model = (dir / "model_resized.pt").string();
    const std::string cmd = pythonPrefix() + "'" + args.python +
                            "' -m transfusion_pose.benchmark_eager --export-at " +
                            std::to_string(args.image_size) + " --source '" + args.model +
                            "' --out '" + model + "' > /dev/null";
    if (std::system(cmd.c_str()) != 0) {
      std::cerr << "benchmark_network: exporting " << args.model << " at " << args.image_size
                << " px failed: " << cmd << "\n";
      cleanup();
      return 1;
    }
  }

  Network::Options options;
  options.threads = args.threads;
  options.warmup_runs = args.warmup;
  options.optimize_for_inference = args.optimize;
  std::unique_ptr<Network> net;
  double load_ms = 0;
  try {
    options.precision = transfusion_pose::parsePrecision(args.precision);
    const auto t_load = std::chrono::steady_clock::now();
    net = std::make_unique<Network>(model, options);
    load_ms = msSince(t_load);
  } catch (const std::exception& e) {
    std::cerr << "benchmark_network: " << e.what() << "\n";
    cleanup();
    return 1;
  }
  const char* cpp_precision = transfusion_pose::precisionName(options.precision);
  const auto bf16 = transfusion_pose::bf16Support();
  const NetworkMetadata& m = net->metadata();
  const int size = m.image_size;

  std::array<SyntheticView, 2> views{makeView(0, size), makeView(1, size)};
  std::array<cv::Mat, 2> crops, rays;
  std::array<std::vector<float>, 2> heatmaps;
  std::array<Decoded, 2> decoded;
  std::vector<double> t_crop, t_norm, t_rays, t_inf, t_dec, t_total;
  for (int i = 0; i < args.warmup + args.runs; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    for (int v = 0; v < 2; ++v) {
      cv::warpAffine(views[v].frame, crops[v], views[v].crop_affine, cv::Size(size, size),
                     cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar::all(0));
    }
    const double crop_ms = msSince(t0);
    const auto t1 = std::chrono::steady_clock::now();
    for (int v = 0; v < 2; ++v) computeRays(views[v], size, m.token_stride, rays[v]);
    const double rays_ms = msSince(t1);
    net->run(crops, rays, heatmaps);
    const auto t2 = std::chrono::steady_clock::now();
    for (int v = 0; v < 2; ++v) decode(heatmaps[v], m, views[v].crop_inverse, decoded[v]);
    const double dec_ms = msSince(t2);
    if (i < args.warmup) continue;
    const auto& st = net->lastStageTimes();
    t_crop.push_back(crop_ms);
    t_norm.push_back(st.normalise_ms);
    t_rays.push_back(rays_ms);
    t_inf.push_back(st.inference_ms);
    t_dec.push_back(dec_ms);
    t_total.push_back(msSince(t0));
  }
  const Summary inf = summarise(t_inf);

  std::printf("benchmark_network: %s%s\n", args.model.c_str(),
              args.image_size > 0 ? (" at " + std::to_string(size) + " px").c_str() : "");
  std::printf("  image_size %d, channels %d, tokens/view %d, gpe_frame %s, fusion %s\n", size,
              m.channels, m.tokensPerView(), m.gpe_frame.c_str(), m.fusion ? "yes" : "no");
  std::printf("  threads %d, precision %s (bf16 units: %s), optimize_for_inference %s,\n",
              args.threads, cpp_precision, bf16.native ? bf16.detail.c_str() : "none",
              args.optimize ? "on" : "off");
  std::printf("  warm-up %d, runs %d, load %.0f ms\n", args.warmup, args.runs, load_ms);
  std::printf("C++ (LibTorch, %s) per pair of views:\n", cpp_precision);
  printRow("crop (warp)", summarise(t_crop));
  printRow("normalise", summarise(t_norm));
  printRow("rays", summarise(t_rays));
  printRow("inference", inf);
  printRow("decode", summarise(t_dec));
  printRow("total", summarise(t_total));

  nlohmann::json result = {{"image_size", size},
                           {"cpp_precision", cpp_precision},
                           {"cpp_ms", inf.median},
                           {"eager_fp32_ms", nullptr},
                           {"eager_bf16_ms", nullptr},
                           {"ratio_vs_eager_fp32", nullptr},
                           {"ratio_vs_eager_bf16", nullptr},
                           {"gflop_per_pair", nullptr},
                           {"cpp_gflops", nullptr},
                           {"blas_core", nullptr}};
  if (args.skip_eager) {
    std::printf("%s\n", result.dump().c_str());
    cleanup();
    return 0;
  }

  for (int v = 0; v < 2; ++v)
    cv::imwrite((dir / ("crop" + std::to_string(v) + ".png")).string(), crops[v]);
  if (!writeFloats(dir / "rays.bin", rays)) {
    std::cerr << "benchmark_network: cannot write inputs into " << dir << "\n";
    cleanup();
    return 1;
  }
  int status = 0;
  const size_t per_view = heatmaps[0].size();
  for (const std::string precision : {"fp32", "bf16"}) {
    const nlohmann::json eager = runEager(args, model, dir, precision);
    if (eager.empty()) {
      status = 1;
      continue;
    }
    const std::vector<float> eager_hm = transfusion_pose::readRawFloats(dir / "eager_heatmaps.bin");
    if (eager_hm.size() != 2 * per_view) {
      std::cerr << "benchmark_network: eager heatmaps have " << eager_hm.size()
                << " floats, expected " << 2 * per_view << "\n";
      status = 1;
      continue;
    }
    const double flops = eager.value("flops", 0.0);
    const double eager_med = eager.value("inference_ms_median", 0.0);
    const Parity p = compare(heatmaps, eager_hm, m);
    std::printf("PyTorch eager %s (%s, attention %s, OpenBLAS %s) per pair of views:\n",
                precision.c_str(), args.python.c_str(),
                eager.value("attention", std::string("?")).c_str(),
                eager.value("blas_core", std::string("?")).c_str());
    std::printf("  %-16s median %9.3f ms   min %9.3f ms\n", "preprocess",
                eager.value("preprocess_ms_median", 0.0), eager.value("preprocess_ms_min", 0.0));
    std::printf("  %-16s median %9.3f ms   min %9.3f ms\n", "inference", eager_med,
                eager.value("inference_ms_min", 0.0));
    std::printf("  compute: %.2f GFLOP per pair -> C++ %.1f GFLOP/s, eager %.1f GFLOP/s\n",
                flops / 1e9, flops / (inf.median * 1e-3) / 1e9, flops / (eager_med * 1e-3) / 1e9);
    std::printf("  speed-up (eager %s / C++ %s inference, medians): %.2fx\n", precision.c_str(),
                cpp_precision, eager_med / inf.median);
    std::printf(
        "  parity C++ %s vs eager %s: max abs diff %.3g (heatmap |max| %.3g), argmax %s (%d of "
        "%d channels differ)\n",
        cpp_precision, precision.c_str(), p.max_diff, p.max_abs,
        p.argmax_changed == 0 ? "unchanged" : "CHANGED", p.argmax_changed, 2 * m.channels);
    result["eager_" + precision + "_ms"] = eager_med;
    result["ratio_vs_eager_" + precision] = eager_med / inf.median;
    result["gflop_per_pair"] = flops / 1e9;
    result["cpp_gflops"] = flops / (inf.median * 1e-3) / 1e9;
    if (precision == "fp32") result["blas_core"] = eager.value("blas_core", std::string("?"));
  }
  if (args.keep_inputs) std::printf("inputs kept in %s\n", dir.c_str());
  std::printf("%s\n", result.dump().c_str());
  cleanup();
  return status;
}
