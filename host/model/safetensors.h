// The safetensors container: an 8-byte little-endian header length N, N bytes of JSON header
// {name: {"dtype", "shape", "data_offsets": [begin, end]}, "__metadata__": {string: string}},
// then the raw little-endian tensor bytes (offsets are relative to the end of the header).
//
// Reading validates the whole file before anything is handed out: a header length past the
// end of the file or over kMaxSafetensorsHeaderBytes, invalid or hostile JSON (bounded depth,
// duplicate keys), unknown dtypes or fields, sizes that do not match dtype x shape, offsets
// outside the data section, overlapping tensors, gaps or trailing bytes. Each is a
// SafetensorsError whose message names the source and the tensor or field.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace cn3d {

struct SafetensorsError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Every dtype of the safetensors format, so a file in another precision is reported by name
// ("has dtype F16, expected F32") rather than as an unknown dtype.
enum class DType { kBool, kU8, kI8, kU16, kI16, kF16, kBF16, kU32, kI32, kF32, kU64, kI64, kF64 };

std::string_view dtype_name(DType dtype);  // "F32", "I64", ...
size_t dtype_size(DType dtype);            // bytes per element
std::optional<DType> parse_dtype(std::string_view name);

inline constexpr uint64_t kMaxSafetensorsHeaderBytes = uint64_t{100} << 20;  // 100 MiB
inline constexpr uint64_t kMaxSafetensorsFileBytes = uint64_t{4} << 30;      // 4 GiB
inline constexpr int kMaxTensorRank = 8;

struct TensorEntry {
  std::string name;
  DType dtype = DType::kF32;
  std::vector<int64_t> shape;  // empty: a scalar (one element)
  uint64_t begin = 0;          // byte range within the data section
  uint64_t end = 0;
  int64_t element_count() const;
  uint64_t byte_size() const { return end - begin; }
};

// "[3, 3, 3, 4, 16]"
std::string shape_string(std::span<const int64_t> shape);

class SafetensorsFile {
 public:
  // Reads the file once into memory and validates it. Unreadable file: SafetensorsError.
  static SafetensorsFile read(const std::filesystem::path& path);
  // Validates `bytes` (a whole file); `source` names it in error messages.
  static SafetensorsFile parse(std::vector<std::byte> bytes, std::string source);

  const std::string& source() const { return source_; }
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  const std::vector<TensorEntry>& tensors() const { return tensors_; }  // in name order
  const TensorEntry* find(std::string_view name) const;                 // nullptr when absent

  std::span<const std::byte> bytes(const TensorEntry& tensor) const;
  // Copies of the tensor's values; a dtype other than the one asked for: SafetensorsError.
  std::vector<float> read_f32(const TensorEntry& tensor) const;
  std::vector<int64_t> read_i64(const TensorEntry& tensor) const;

 private:
  template <typename T>
  std::vector<T> read_as(const TensorEntry& tensor, DType dtype) const;

  std::string source_;
  std::vector<std::byte> file_;
  uint64_t data_start_ = 0;
  std::map<std::string, std::string> metadata_;
  std::vector<TensorEntry> tensors_;
};

struct TensorToWrite {
  std::string name;
  DType dtype = DType::kF32;
  std::vector<int64_t> shape;
  std::vector<std::byte> bytes;  // little-endian, element_count * dtype_size bytes
};
TensorToWrite f32_tensor(std::string name, std::vector<int64_t> shape,
                         std::span<const float> values);
TensorToWrite i64_tensor(std::string name, std::vector<int64_t> shape,
                         std::span<const int64_t> values);

// The file's bytes: tensors laid out in the order given, the header padded with spaces to a
// multiple of 8 bytes (so every F32 tensor starts 4-byte aligned). Deterministic: same input,
// same bytes. Invalid input (duplicate or empty names, byte count not matching dtype x shape):
// SafetensorsError.
std::vector<std::byte> serialize_safetensors(std::span<const TensorToWrite> tensors,
                                             const std::map<std::string, std::string>& metadata);
void write_safetensors(const std::filesystem::path& path, std::span<const TensorToWrite> tensors,
                       const std::map<std::string, std::string>& metadata);

}  // namespace cn3d
