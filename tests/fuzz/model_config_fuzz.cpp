// The model config parser (parse_model_config: strict JSON, then field-by-field parsing and
// ModelConfig::validate), as the model loader calls it on the metadata string. An accepted
// config must survive to_json exactly and give a tensor list with positive, bounded shapes.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "host/model/model_config.h"
#include "host/model/model_file.h"
#include "tests/fuzz/fuzz_check.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using cn3d::fuzz::check;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  cn3d::ModelConfig config;
  try {
    config = cn3d::parse_model_config(text);
  } catch (const cn3d::ModelConfigError&) {
    return 0;  // the one documented failure; anything else escapes and is a finding
  }
  const std::string json = cn3d::to_json(config);
  const cn3d::ModelConfig again = cn3d::parse_model_config(json);
  check(cn3d::to_json(again) == json, "to_json does not read back exactly");
  for (const auto& spec : cn3d::expected_tensors(config)) {
    for (const int64_t dim : spec.shape) check(dim >= 1, "a tensor with an empty dimension");
    // Conv2d weights are the largest: 1024 x 4096 x 3 x 3 at the config limits.
    check(spec.element_count() <= int64_t{1} << 26, "a tensor over the config limits' size");
  }
  return 0;
}
