#include "host/cli/args.h"

#include <algorithm>
#include <charconv>

namespace cn3d::cli {

Args::Args(const std::vector<std::string>& argv, const std::vector<OptionSpec>& specs) {
  for (size_t i = 0; i < argv.size(); ++i) {
    const std::string& word = argv[i];
    if (!word.starts_with("--")) throw UsageError("unexpected argument '" + word + "'");
    const std::string name = word.substr(2);
    const auto spec = std::find_if(specs.begin(), specs.end(),
                                   [&](const OptionSpec& s) { return s.name == name; });
    if (spec == specs.end()) throw UsageError("unknown option '" + word + "'");
    if (values_.count(name)) throw UsageError("option '" + word + "' given twice");
    if (!spec->takes_value) {
      values_[name] = "";
      continue;
    }
    if (i + 1 >= argv.size()) throw UsageError("option '" + word + "' needs a value");
    values_[name] = argv[++i];
  }
}

std::optional<std::string> Args::get(const std::string& name) const {
  const auto it = values_.find(name);
  if (it == values_.end()) return std::nullopt;
  return it->second;
}

std::string Args::get_or(const std::string& name, const std::string& fallback) const {
  return get(name).value_or(fallback);
}

std::string Args::required(const std::string& name) const {
  const auto value = get(name);
  if (!value) throw UsageError("missing required option --" + name);
  return *value;
}

long long Args::get_int(const std::string& name, long long fallback, long long min,
                        long long max) const {
  const auto text = get(name);
  if (!text) return fallback;
  long long value = 0;
  const auto [end, error] = std::from_chars(text->data(), text->data() + text->size(), value);
  if (error != std::errc() || end != text->data() + text->size() || value < min || value > max)
    throw UsageError("--" + name + " must be an integer in " + std::to_string(min) + ".." +
                     std::to_string(max) + ", got '" + *text + "'");
  return value;
}

std::string describe_options(const std::vector<OptionSpec>& specs) {
  std::string text;
  for (const auto& spec : specs) {
    std::string left = "  --" + spec.name + (spec.takes_value ? " VALUE" : "");
    left.resize(std::max<size_t>(left.size() + 2, 26), ' ');
    text += left + spec.help + "\n";
  }
  return text;
}

}  // namespace cn3d::cli
