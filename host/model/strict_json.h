// JSON parsing for untrusted files (model headers and configs): bounded nesting depth and
// duplicate keys rejected (nlohmann keeps the last duplicate silently; a model file must not
// mean two things).
#pragma once

#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <string_view>

namespace cn3d {

struct JsonError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Parses `text` as one JSON value. Syntax errors, invalid UTF-8, nesting deeper than
// `max_depth` (the root value is depth 0) or a key repeated within one object: JsonError whose
// message starts with `what` ("model config", "safetensors header of m.safetensors", ...).
nlohmann::json parse_strict_json(std::string_view text, const std::string& what, int max_depth);

}  // namespace cn3d
