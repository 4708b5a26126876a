// Raw little-endian float32 files (numpy's ndarray.tofile), the format of the parity fixtures
// that the Python side writes for the C++ network tests and benchmark.
#pragma once

#include <filesystem>
#include <fstream>
#include <vector>

namespace transfusion_pose {

// The whole file as floats; empty when it cannot be opened (callers check the size they expect).
inline std::vector<float> readRawFloats(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::vector<float> data;
  if (!in) return data;
  in.seekg(0, std::ios::end);
  data.resize(static_cast<size_t>(in.tellg()) / sizeof(float));
  in.seekg(0);
  in.read(reinterpret_cast<char*>(data.data()),
          static_cast<std::streamsize>(data.size() * sizeof(float)));
  return data;
}

}  // namespace transfusion_pose
