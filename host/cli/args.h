// A small, strict command-line parser: `--name value` options and `--flag` switches, each
// declared by the command; anything undeclared or malformed is a UsageError.
#pragma once

#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace cn3d::cli {

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct OptionSpec {
  std::string name;  // without the leading "--"
  std::string help;
  bool takes_value = true;
};

class Args {
 public:
  Args(const std::vector<std::string>& argv, const std::vector<OptionSpec>& specs);

  bool has(const std::string& name) const { return values_.count(name) != 0; }
  std::optional<std::string> get(const std::string& name) const;
  std::string get_or(const std::string& name, const std::string& fallback) const;
  std::string required(const std::string& name) const;
  // Integer option within [min, max]; UsageError naming the option otherwise.
  long long get_int(const std::string& name, long long fallback, long long min,
                    long long max) const;

 private:
  std::map<std::string, std::string> values_;
};

// "  --name VALUE  help" lines for a command's usage text.
std::string describe_options(const std::vector<OptionSpec>& specs);

}  // namespace cn3d::cli
