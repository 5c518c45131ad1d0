#include "host/model/strict_json.h"

#include <set>
#include <vector>

namespace cn3d {

nlohmann::json parse_strict_json(std::string_view text, const std::string& what, int max_depth) {
  using json = nlohmann::json;
  std::vector<std::set<std::string>> open_objects;
  const json::parser_callback_t check = [&](int depth, json::parse_event_t event,
                                            json& parsed) -> bool {
    if (depth > max_depth)
      throw JsonError(what + ": JSON nested deeper than " + std::to_string(max_depth) + " levels");
    switch (event) {
      case json::parse_event_t::object_start:
        open_objects.emplace_back();
        break;
      case json::parse_event_t::object_end:
        if (!open_objects.empty()) open_objects.pop_back();
        break;
      case json::parse_event_t::key: {
        const std::string& key = parsed.get_ref<const std::string&>();
        if (!open_objects.empty() && !open_objects.back().insert(key).second)
          throw JsonError(what + ": duplicate key \"" + key + "\"");
        break;
      }
      default:
        break;
    }
    return true;
  };
  try {
    return json::parse(text.begin(), text.end(), check);
  } catch (const json::exception& error) {
    throw JsonError(what + ": invalid JSON: " + error.what());
  }
}

}  // namespace cn3d
