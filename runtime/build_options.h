// Compile-time tunables of a kernel, passed as -D defines. Every tunable also has a default at
// the top of its .cl file (#ifndef NAME / #define NAME ...), so a .cl file builds on its own.
#pragma once

#include <map>
#include <string>

namespace cn3d::rt {

class BuildOptions {
 public:
  BuildOptions& define(const std::string& name, long long value) {
    defines_[name] = std::to_string(value);
    return *this;
  }
  BuildOptions& define(const std::string& name, const std::string& value) {
    defines_[name] = value;
    return *this;
  }
  // "-cl-std=CL1.2 -DA=1 -DB=2", sorted by name so equal option sets give equal cache keys.
  std::string str() const {
    std::string text = "-cl-std=CL1.2";
    for (const auto& [name, value] : defines_) text += " -D" + name + "=" + value;
    return text;
  }

 private:
  std::map<std::string, std::string> defines_;
};

}  // namespace cn3d::rt
