// Command-line parsing shared by the tools: numbers must be whole strings ("3x" is an error), and
// a usage error names the tool and the flag, prints the usage and exits with status 2.
#pragma once

#include <cstdlib>
#include <iostream>
#include <stdexcept>
#include <string>

namespace transfusion_pose {

struct Cli {
  const char* tool;
  const char* usage;

  [[noreturn]] void usageError(const std::string& message) const {
    std::cerr << tool << ": error: " << message << "\n\n" << usage;
    std::exit(2);
  }
  int parseInt(const std::string& flag, const std::string& value) const {
    try {
      size_t used = 0;
      const int v = std::stoi(value, &used);
      if (used == value.size()) return v;
    } catch (const std::exception&) {
    }
    usageError(flag + ": expected an integer, got '" + value + "'");
  }
  double parseDouble(const std::string& flag, const std::string& value) const {
    try {
      size_t used = 0;
      const double v = std::stod(value, &used);
      if (used == value.size()) return v;
    } catch (const std::exception&) {
    }
    usageError(flag + ": expected a number, got '" + value + "'");
  }
};

}  // namespace transfusion_pose
