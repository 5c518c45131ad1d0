#include <set>
#include <sstream>
#include <stdexcept>

#include "runtime/embedded_sources.h"

namespace cn3d::rt {
namespace {

std::string_view lookup(std::string_view name) {
  const auto& sources = embedded_kernel_sources();
  const auto it = sources.find(name);
  if (it == sources.end()) {
    std::string known;
    for (const auto& [file, text] : sources) known.append(" ").append(file);
    throw std::invalid_argument("no embedded kernel source '" + std::string(name) +
                                "'; embedded:" + known);
  }
  return it->second;
}

// Returns the name inside `#include "name"`, or an empty view if the line is no such include.
std::string_view quoted_include(std::string_view line) {
  const auto start = line.find_first_not_of(" \t");
  if (start == std::string_view::npos || line.substr(start, 1) != "#") return {};
  line.remove_prefix(start + 1);
  line.remove_prefix(std::min(line.find_first_not_of(" \t"), line.size()));
  if (!line.starts_with("include")) return {};
  const auto open = line.find('"');
  const auto close = open == std::string_view::npos ? open : line.find('"', open + 1);
  if (close == std::string_view::npos) return {};
  return line.substr(open + 1, close - open - 1);
}

void expand(std::string_view name, std::set<std::string, std::less<>>& seen, std::ostream& out) {
  if (!seen.insert(std::string(name)).second) return;
  const std::string_view text = lookup(name);
  out << "#line 1 \"" << name << "\"\n";
  size_t line_number = 0;
  for (size_t pos = 0; pos < text.size();) {
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    const std::string_view line = text.substr(pos, end - pos);
    ++line_number;
    if (const auto included = quoted_include(line); !included.empty()) {
      expand(included, seen, out);
      out << "#line " << line_number + 1 << " \"" << name << "\"\n";
    } else {
      out << line << '\n';
    }
    pos = end + 1;
  }
}

}  // namespace

std::string kernel_source(std::string_view file_name) {
  std::set<std::string, std::less<>> seen;
  std::ostringstream out;
  expand(file_name, seen, out);
  return out.str();
}

}  // namespace cn3d::rt
