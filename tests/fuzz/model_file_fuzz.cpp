// The model loader as Model::load runs it after reading the file: SafetensorsFile::parse (header
// length, strict JSON, entries, offsets tiling the data) and Model::from_safetensors (config
// from the metadata, every tensor's dtype and shape against the config, values). An accepted
// model must serialize and load back with the same tensors.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

#include "host/model/model_file.h"
#include "host/model/safetensors.h"
#include "tests/fuzz/fuzz_check.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using cn3d::fuzz::check;
  std::vector<std::byte> bytes(size);
  if (size) std::memcpy(bytes.data(), data, size);
  cn3d::SafetensorsFile file;
  try {
    file = cn3d::SafetensorsFile::parse(std::move(bytes), "fuzz input");
  } catch (const cn3d::SafetensorsError&) {
    return 0;
  }
  for (const auto& tensor : file.tensors()) {
    check(file.find(tensor.name) == &tensor, "find() does not return the entry");
    const auto span = file.bytes(tensor);
    check(span.size() == tensor.byte_size(), "tensor bytes differ from its data_offsets");
    check(static_cast<uint64_t>(tensor.element_count()) * cn3d::dtype_size(tensor.dtype) ==
              tensor.byte_size(),
          "element count x dtype size differs from the byte range");
    if (tensor.dtype == cn3d::DType::kF32)
      check(file.read_f32(tensor).size() == static_cast<size_t>(tensor.element_count()),
            "read_f32 size");
  }
  try {
    const cn3d::Model model = cn3d::Model::from_safetensors(file);
    const cn3d::Model again = cn3d::Model::from_safetensors(
        cn3d::SafetensorsFile::parse(cn3d::serialize_model(model), "round trip"));
    check(again.weights() == model.weights(), "serialize_model does not load back the same");
  } catch (const cn3d::SafetensorsError&) {
  } catch (const cn3d::ModelConfigError&) {
  } catch (const cn3d::ModelFileError&) {
  }
  return 0;
}
