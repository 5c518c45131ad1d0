#include "host/model/safetensors.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cstring>
#include <fstream>
#include <limits>
#include <set>

#include "host/model/strict_json.h"

namespace cn3d {
namespace {

static_assert(std::endian::native == std::endian::little,
              "safetensors data is little-endian; this reader copies it as is");

using json = nlohmann::json;

struct DTypeInfo {
  DType dtype;
  std::string_view name;
  size_t size;
};
constexpr std::array<DTypeInfo, 13> kDTypes = {{{DType::kBool, "BOOL", 1},
                                                {DType::kU8, "U8", 1},
                                                {DType::kI8, "I8", 1},
                                                {DType::kU16, "U16", 2},
                                                {DType::kI16, "I16", 2},
                                                {DType::kF16, "F16", 2},
                                                {DType::kBF16, "BF16", 2},
                                                {DType::kU32, "U32", 4},
                                                {DType::kI32, "I32", 4},
                                                {DType::kF32, "F32", 4},
                                                {DType::kU64, "U64", 8},
                                                {DType::kI64, "I64", 8},
                                                {DType::kF64, "F64", 8}}};

const DTypeInfo& info(DType dtype) {
  for (const auto& entry : kDTypes)
    if (entry.dtype == dtype) return entry;
  throw SafetensorsError("unknown DType value");
}

// Header JSON: root object (0) > tensor object (1) > shape / data_offsets array (2) > numbers.
constexpr int kMaxHeaderDepth = 3;

[[noreturn]] void fail(const std::string& source, const std::string& message) {
  throw SafetensorsError(source + ": " + message);
}

uint64_t non_negative_integer(const json& value, const std::string& source,
                              const std::string& field) {
  if (value.is_number_unsigned()) return value.get<uint64_t>();
  if (value.is_number_integer())  // a signed integer that is not unsigned: negative
    fail(source, field + " is negative (" + value.dump() + ")");
  fail(source, field + " must be a non-negative integer, got " + value.dump());
}

TensorEntry parse_entry(const std::string& name, const json& value, const std::string& source) {
  const std::string where = "tensor '" + name + "'";
  if (name.empty()) fail(source, "a tensor has an empty name");
  if (!value.is_object()) fail(source, where + ": entry must be an object, got " + value.dump());
  for (const auto& [key, unused] : value.items())
    if (key != "dtype" && key != "shape" && key != "data_offsets")
      fail(source, where + ": unknown field \"" + key + "\"");
  for (const char* key : {"dtype", "shape", "data_offsets"})
    if (!value.contains(key)) fail(source, where + ": missing field \"" + key + "\"");

  TensorEntry entry;
  entry.name = name;
  const json& dtype = value.at("dtype");
  if (!dtype.is_string()) fail(source, where + ": dtype must be a string, got " + dtype.dump());
  const auto parsed = parse_dtype(dtype.get_ref<const std::string&>());
  if (!parsed) fail(source, where + ": unknown dtype " + dtype.dump());
  entry.dtype = *parsed;

  const json& shape = value.at("shape");
  if (!shape.is_array()) fail(source, where + ": shape must be an array, got " + shape.dump());
  if (shape.size() > static_cast<size_t>(kMaxTensorRank))
    fail(source, where + ": rank " + std::to_string(shape.size()) + " exceeds " +
                     std::to_string(kMaxTensorRank));
  // The product of the non-zero dimensions must fit int64, so that TensorEntry::element_count
  // (an int64 product in shape order) cannot overflow even when a zero dimension makes the
  // count 0: [2^62, 2, 0] used to pass as an empty tensor and overflow there.
  constexpr uint64_t kMaxCount = static_cast<uint64_t>(std::numeric_limits<int64_t>::max());
  uint64_t nonzero_product = 1;
  bool empty = false;
  bool overflow = false;
  for (size_t i = 0; i < shape.size(); ++i) {
    const uint64_t dim =
        non_negative_integer(shape[i], source, where + ": shape[" + std::to_string(i) + "]");
    if (dim > kMaxCount) fail(source, where + ": shape[" + std::to_string(i) + "] is too large");
    if (dim == 0)
      empty = true;
    else if (nonzero_product > kMaxCount / dim)
      overflow = true;
    else
      nonzero_product *= dim;
    entry.shape.push_back(static_cast<int64_t>(dim));
  }
  const uint64_t count = empty ? 0 : nonzero_product;
  const size_t element = dtype_size(entry.dtype);
  if (overflow || count > std::numeric_limits<uint64_t>::max() / element)
    fail(source, where + ": shape " + shape_string(entry.shape) + " is too large");

  const json& offsets = value.at("data_offsets");
  if (!offsets.is_array() || offsets.size() != 2)
    fail(source, where + ": data_offsets must be [begin, end], got " + offsets.dump());
  entry.begin = non_negative_integer(offsets[0], source, where + ": data_offsets[0]");
  entry.end = non_negative_integer(offsets[1], source, where + ": data_offsets[1]");
  if (entry.end < entry.begin)
    fail(source, where + ": data_offsets " + offsets.dump() + " end before they begin");
  if (entry.end - entry.begin != count * element)
    fail(source, where + ": data_offsets " + offsets.dump() + " hold " +
                     std::to_string(entry.end - entry.begin) + " bytes but " +
                     std::string(dtype_name(entry.dtype)) + " " + shape_string(entry.shape) +
                     " needs " + std::to_string(count * element));
  return entry;
}

}  // namespace

std::string_view dtype_name(DType dtype) { return info(dtype).name; }
size_t dtype_size(DType dtype) { return info(dtype).size; }

std::optional<DType> parse_dtype(std::string_view name) {
  for (const auto& entry : kDTypes)
    if (entry.name == name) return entry.dtype;
  return std::nullopt;
}

int64_t TensorEntry::element_count() const {
  int64_t count = 1;
  for (const int64_t dim : shape) count *= dim;
  return count;
}

std::string shape_string(std::span<const int64_t> shape) {
  std::string text = "[";
  for (size_t i = 0; i < shape.size(); ++i) text += (i ? ", " : "") + std::to_string(shape[i]);
  return text + "]";
}

SafetensorsFile SafetensorsFile::read(const std::filesystem::path& path) {
  const std::string source = path.string();
  std::error_code error;
  if (!std::filesystem::is_regular_file(path, error))
    fail(source, std::filesystem::exists(path, error) ? "not a regular file" : "no such file");
  const uintmax_t size = std::filesystem::file_size(path, error);
  if (error) fail(source, "cannot read its size: " + error.message());
  if (size > kMaxSafetensorsFileBytes)
    fail(source, "file of " + std::to_string(size) + " bytes exceeds the " +
                     std::to_string(kMaxSafetensorsFileBytes) + "-byte limit");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(source, "cannot open");
  std::vector<std::byte> bytes(static_cast<size_t>(size));
  in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(size));
  if (in.gcount() != static_cast<std::streamsize>(size)) fail(source, "read error");
  return parse(std::move(bytes), source);
}

SafetensorsFile SafetensorsFile::parse(std::vector<std::byte> bytes, std::string source) {
  SafetensorsFile file;
  file.source_ = std::move(source);
  const std::string& src = file.source_;
  const uint64_t size = bytes.size();
  if (size < 8)
    fail(src,
         "truncated: " + std::to_string(size) + " bytes, shorter than the 8-byte header length");
  uint64_t header_size = 0;
  std::memcpy(&header_size, bytes.data(), 8);
  if (header_size > kMaxSafetensorsHeaderBytes)
    fail(src, "header length " + std::to_string(header_size) + " exceeds the " +
                  std::to_string(kMaxSafetensorsHeaderBytes) + "-byte limit");
  if (header_size > size - 8)
    fail(src, "truncated: header length " + std::to_string(header_size) + " is larger than the " +
                  std::to_string(size - 8) + " bytes that follow it");
  const std::string_view header(reinterpret_cast<const char*>(bytes.data()) + 8, header_size);
  if (header.empty() || header.front() != '{')
    fail(src, "header is not a JSON object (it must start with '{')");
  json root;
  try {
    root = parse_strict_json(header, src + ": header", kMaxHeaderDepth);
  } catch (const JsonError& error) {
    throw SafetensorsError(error.what());
  }
  if (!root.is_object()) fail(src, "header is not a JSON object");

  file.data_start_ = 8 + header_size;
  const uint64_t data_size = size - file.data_start_;
  for (const auto& [key, value] : root.items()) {
    if (key == "__metadata__") {
      if (!value.is_object()) fail(src, "__metadata__ must be an object of strings");
      for (const auto& [meta_key, meta_value] : value.items()) {
        if (!meta_value.is_string())
          fail(src, "__metadata__[\"" + meta_key + "\"] must be a string, got " +
                        meta_value.dump().substr(0, 80));
        file.metadata_.emplace(meta_key, meta_value.get<std::string>());
      }
      continue;
    }
    TensorEntry entry = parse_entry(key, value, src);
    if (entry.end > data_size)
      fail(src, "tensor '" + key + "': data_offsets [" + std::to_string(entry.begin) + ", " +
                    std::to_string(entry.end) + "] lie outside the data section of " +
                    std::to_string(data_size) + " bytes (truncated file or bad offsets)");
    file.tensors_.push_back(std::move(entry));
  }

  // The tensors must tile the data section exactly: no overlap, no gap, nothing after.
  std::vector<const TensorEntry*> by_offset;
  for (const auto& entry : file.tensors_) by_offset.push_back(&entry);
  std::sort(by_offset.begin(), by_offset.end(), [](const TensorEntry* a, const TensorEntry* b) {
    return a->begin != b->begin ? a->begin < b->begin : a->end < b->end;
  });
  uint64_t covered = 0;
  const TensorEntry* previous = nullptr;
  for (const TensorEntry* entry : by_offset) {
    if (entry->begin < covered)
      fail(src, "tensors '" + previous->name + "' and '" + entry->name + "' overlap (bytes " +
                    std::to_string(entry->begin) + " to " + std::to_string(covered) + ")");
    if (entry->begin > covered)
      fail(src, "bytes " + std::to_string(covered) + " to " + std::to_string(entry->begin) +
                    " of the data section belong to no tensor (before '" + entry->name + "')");
    if (entry->end > covered) {
      covered = entry->end;
      previous = entry;
    }
  }
  if (covered != data_size)
    fail(src, std::to_string(data_size - covered) +
                  " bytes after the last tensor's data_offsets (the file is longer than its "
                  "header says)");
  file.file_ = std::move(bytes);
  return file;
}

const TensorEntry* SafetensorsFile::find(std::string_view name) const {
  const auto it =
      std::lower_bound(tensors_.begin(), tensors_.end(), name,
                       [](const TensorEntry& e, std::string_view n) { return e.name < n; });
  return it != tensors_.end() && it->name == name ? &*it : nullptr;
}

std::span<const std::byte> SafetensorsFile::bytes(const TensorEntry& tensor) const {
  return {file_.data() + data_start_ + tensor.begin, tensor.byte_size()};
}

template <typename T>
std::vector<T> SafetensorsFile::read_as(const TensorEntry& tensor, DType dtype) const {
  if (tensor.dtype != dtype)
    fail(source_, "tensor '" + tensor.name + "' has dtype " +
                      std::string(dtype_name(tensor.dtype)) + ", expected " +
                      std::string(dtype_name(dtype)));
  std::vector<T> values(static_cast<size_t>(tensor.element_count()));
  // An empty tensor has no storage to copy (and memcpy from/to null is undefined even for 0).
  if (!values.empty()) std::memcpy(values.data(), bytes(tensor).data(), tensor.byte_size());
  return values;
}

std::vector<float> SafetensorsFile::read_f32(const TensorEntry& tensor) const {
  return read_as<float>(tensor, DType::kF32);
}

std::vector<int64_t> SafetensorsFile::read_i64(const TensorEntry& tensor) const {
  return read_as<int64_t>(tensor, DType::kI64);
}

namespace {
template <typename T>
TensorToWrite make_tensor(std::string name, DType dtype, std::vector<int64_t> shape,
                          std::span<const T> values) {
  TensorToWrite tensor{std::move(name), dtype, std::move(shape),
                       std::vector<std::byte>(values.size_bytes())};
  if (!values.empty()) std::memcpy(tensor.bytes.data(), values.data(), values.size_bytes());
  return tensor;
}
}  // namespace

TensorToWrite f32_tensor(std::string name, std::vector<int64_t> shape,
                         std::span<const float> values) {
  return make_tensor(std::move(name), DType::kF32, std::move(shape), values);
}

TensorToWrite i64_tensor(std::string name, std::vector<int64_t> shape,
                         std::span<const int64_t> values) {
  return make_tensor(std::move(name), DType::kI64, std::move(shape), values);
}

std::vector<std::byte> serialize_safetensors(std::span<const TensorToWrite> tensors,
                                             const std::map<std::string, std::string>& metadata) {
  const std::string src = "safetensors writer";
  json header = json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  uint64_t offset = 0;
  for (const auto& tensor : tensors) {
    if (tensor.name.empty() || tensor.name == "__metadata__")
      fail(src, "invalid tensor name \"" + tensor.name + "\"");
    if (header.contains(tensor.name)) fail(src, "duplicate tensor '" + tensor.name + "'");
    uint64_t count = 1;
    for (const int64_t dim : tensor.shape) {
      if (dim < 0) fail(src, "tensor '" + tensor.name + "' has a negative dimension");
      count *= static_cast<uint64_t>(dim);
    }
    if (count * dtype_size(tensor.dtype) != tensor.bytes.size())
      fail(src, "tensor '" + tensor.name + "': " + std::to_string(tensor.bytes.size()) +
                    " bytes do not match " + std::string(dtype_name(tensor.dtype)) + " " +
                    shape_string(tensor.shape));
    header[tensor.name] = {{"dtype", dtype_name(tensor.dtype)},
                           {"shape", tensor.shape},
                           {"data_offsets", {offset, offset + tensor.bytes.size()}}};
    offset += tensor.bytes.size();
  }
  std::string text = header.dump();
  while ((8 + text.size()) % 8 != 0) text.push_back(' ');
  std::vector<std::byte> out(8 + text.size() + offset);
  const uint64_t header_size = text.size();
  std::memcpy(out.data(), &header_size, 8);
  std::memcpy(out.data() + 8, text.data(), text.size());
  size_t at = 8 + text.size();
  for (const auto& tensor : tensors) {
    if (!tensor.bytes.empty())
      std::memcpy(out.data() + at, tensor.bytes.data(), tensor.bytes.size());
    at += tensor.bytes.size();
  }
  return out;
}

void write_safetensors(const std::filesystem::path& path, std::span<const TensorToWrite> tensors,
                       const std::map<std::string, std::string>& metadata) {
  const std::vector<std::byte> bytes = serialize_safetensors(tensors, metadata);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw SafetensorsError(path.string() + ": cannot open for writing");
  out.write(reinterpret_cast<const char*>(bytes.data()),
            static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) throw SafetensorsError(path.string() + ": write failed");
}

}  // namespace cn3d
