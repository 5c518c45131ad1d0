// The KITTI label / detection parser (parse_file, which read_file calls on the file's text).
// Every accepted object must format (format_line, the writer of results) into a line that
// parses back with the same type, occlusion and score presence.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "host/kitti/label.h"
#include "tests/fuzz/fuzz_check.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using cn3d::fuzz::check;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  std::vector<cn3d::kitti::Object> objects;
  try {
    objects = cn3d::kitti::parse_file(text, "fuzz input");
  } catch (const std::runtime_error&) {
    return 0;
  }
  for (const auto& object : objects) {
    const std::string line = cn3d::kitti::format_line(object);
    cn3d::kitti::Object again;
    try {
      again = cn3d::kitti::parse_line(line, "round trip");
    } catch (const std::runtime_error&) {
      check(false, "format_line wrote a line that parse_line rejects");
    }
    check(again.type == object.type, "type changed in the round trip");
    check(again.occluded == object.occluded, "occlusion changed in the round trip");
    check(again.score.has_value() == object.score.has_value(), "score appeared or vanished");
  }
  return 0;
}
