// Compile-time tunables of a kernel, passed as -D defines. Every tunable also has a default at
// the top of its .cl file (#ifndef NAME / #define NAME ...), so a .cl file builds on its own.
#pragma once

#include <map>
#include <set>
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
  // A compiler flag other than a define, e.g. "-cl-fp32-correctly-rounded-divide-sqrt".
  BuildOptions& flag(const std::string& text) {
    flags_.insert(text);
    return *this;
  }
  // "-cl-std=CL1.2 -flag -DA=1 -DB=2", flags and defines sorted so equal option sets give equal
  // cache keys.
  std::string str() const {
    std::string text = "-cl-std=CL1.2";
    for (const auto& text_flag : flags_) text += " " + text_flag;
    for (const auto& [name, value] : defines_) text += " -D" + name + "=" + value;
    return text;
  }

 private:
  std::set<std::string> flags_;
  std::map<std::string, std::string> defines_;
};

}  // namespace cn3d::rt
