// The safetensors reader and writer: round trips, and every malformed or hostile file is a
// SafetensorsError naming what is wrong (never a crash, never a silent partial read).
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <string>

#include <unistd.h>

#include "host/model/safetensors.h"
#include "host/util/rng.h"

namespace cn3d {
namespace {

// A file from a raw header text and `data_bytes` zero bytes of data.
std::vector<std::byte> raw_file(const std::string& header, size_t data_bytes) {
  std::vector<std::byte> out(8 + header.size() + data_bytes);
  const uint64_t size = header.size();
  std::memcpy(out.data(), &size, 8);
  std::memcpy(out.data() + 8, header.data(), header.size());
  return out;
}

std::string error_of(std::vector<std::byte> bytes) {
  try {
    SafetensorsFile::parse(std::move(bytes), "test.safetensors");
  } catch (const SafetensorsError& error) {
    return error.what();
  }
  return "(no error)";
}

std::string error_of_header(const std::string& header, size_t data_bytes) {
  return error_of(raw_file(header, data_bytes));
}

#define EXPECT_ERROR(message, fragment) \
  EXPECT_NE(std::string(message).find(fragment), std::string::npos) << (message)

std::vector<TensorToWrite> sample_tensors() {
  const std::vector<float> a = {1.0f, -2.5f, 3.25f, 1e-30f, -0.0f, 7.0f};
  const std::vector<int64_t> count = {123456789012345};
  const std::vector<float> b = {42.0f};
  return {f32_tensor("layer.weight", {2, 3}, a), i64_tensor("layer.num_batches_tracked", {}, count),
          f32_tensor("empty", {0, 4}, {}), f32_tensor("scalar.b", {1}, b)};
}

TEST(Safetensors, RoundTrip) {
  const auto tensors = sample_tensors();
  const std::map<std::string, std::string> metadata = {{"key", "value \"quoted\""}, {"k2", ""}};
  const std::vector<std::byte> bytes = serialize_safetensors(tensors, metadata);
  uint64_t header = 0;
  std::memcpy(&header, bytes.data(), 8);
  EXPECT_EQ((8 + header) % 8, 0u) << "header padded so the data section is 8-byte aligned";

  const SafetensorsFile file = SafetensorsFile::parse(bytes, "memory");
  EXPECT_EQ(file.metadata(), metadata);
  ASSERT_EQ(file.tensors().size(), 4u);
  const TensorEntry* weight = file.find("layer.weight");
  ASSERT_NE(weight, nullptr);
  EXPECT_EQ(weight->dtype, DType::kF32);
  EXPECT_EQ(weight->shape, (std::vector<int64_t>{2, 3}));
  const std::vector<float> values = file.read_f32(*weight);
  EXPECT_EQ(std::memcmp(values.data(), tensors[0].bytes.data(), 24), 0) << "bit-exact, -0 kept";
  const TensorEntry* count = file.find("layer.num_batches_tracked");
  ASSERT_NE(count, nullptr);
  EXPECT_TRUE(count->shape.empty());
  EXPECT_EQ(file.read_i64(*count), (std::vector<int64_t>{123456789012345}));
  EXPECT_EQ(file.read_f32(*file.find("empty")).size(), 0u);
  EXPECT_EQ(file.find("absent"), nullptr);

  // Through the file system, and deterministic: the same input gives the same bytes.
  const auto path = std::filesystem::temp_directory_path() /
                    ("cn3d_safetensors_roundtrip_" + std::to_string(::getpid()) + ".st");
  write_safetensors(path, tensors, metadata);
  const SafetensorsFile reread = SafetensorsFile::read(path);
  EXPECT_EQ(reread.read_f32(*reread.find("scalar.b")), (std::vector<float>{42.0f}));
  EXPECT_EQ(serialize_safetensors(tensors, metadata), bytes);
  std::filesystem::remove(path);
}

TEST(Safetensors, WrongDtypeIsNamed) {
  const std::string header = R"({"half":{"dtype":"F16","shape":[2],"data_offsets":[0,4]},)"
                             R"("double":{"dtype":"F64","shape":[1],"data_offsets":[4,12]}})";
  const SafetensorsFile file = SafetensorsFile::parse(raw_file(header, 12), "t");
  try {
    file.read_f32(*file.find("half"));
    FAIL() << "F16 read as F32";
  } catch (const SafetensorsError& error) {
    EXPECT_ERROR(error.what(), "tensor 'half' has dtype F16, expected F32");
  }
  EXPECT_THROW(file.read_f32(*file.find("double")), SafetensorsError);
  EXPECT_THROW(file.read_i64(*file.find("double")), SafetensorsError);
}

TEST(Safetensors, TruncatedAtEveryByte) {
  const std::vector<std::byte> bytes = serialize_safetensors(sample_tensors(), {{"m", "x"}});
  uint64_t header = 0;
  std::memcpy(&header, bytes.data(), 8);
  for (size_t cut = 0; cut < bytes.size(); ++cut) {
    const std::string message = error_of({bytes.begin(), bytes.begin() + static_cast<long>(cut)});
    if (cut < 8)
      EXPECT_ERROR(message, "shorter than the 8-byte header length");
    else if (cut < 8 + header)
      EXPECT_ERROR(message, "is larger than the");
    else
      EXPECT_ERROR(message, "outside the data section");
  }
}

TEST(Safetensors, HeaderLength) {
  std::vector<std::byte> bytes = serialize_safetensors(sample_tensors(), {});
  uint64_t length = uint64_t{1} << 62;
  std::memcpy(bytes.data(), &length, 8);
  EXPECT_ERROR(error_of(bytes), "exceeds the 104857600-byte limit");
  length = bytes.size() - 7;
  std::memcpy(bytes.data(), &length, 8);
  EXPECT_ERROR(error_of(bytes), "truncated: header length");
  length = 0;
  std::memcpy(bytes.data(), &length, 8);
  EXPECT_ERROR(error_of(bytes), "not a JSON object");
}

TEST(Safetensors, InvalidJson) {
  EXPECT_ERROR(error_of_header("{\"a\":", 0), "invalid JSON");
  EXPECT_ERROR(error_of_header("{\"a\":1} trailing", 0), "invalid JSON");
  EXPECT_ERROR(error_of_header("[1, 2]", 0), "must start with '{'");
  EXPECT_ERROR(error_of_header("{\"a\":1}", 0), "tensor 'a': entry must be an object");
  EXPECT_ERROR(error_of_header("{\"\\u00zz\":1}", 0), "invalid JSON");
  EXPECT_ERROR(error_of_header("{\"\xff\xfe\":1}", 0), "invalid JSON");  // not UTF-8
  EXPECT_ERROR(error_of_header("{\"__metadata__\":{\"k\":1}}", 0),
               "__metadata__[\"k\"] must be a string");
  EXPECT_ERROR(error_of_header("{\"__metadata__\":[]}", 0), "__metadata__ must be an object");
}

TEST(Safetensors, HostileJson) {
  // Deep nesting is refused at a small depth, whatever the length (no stack exhaustion).
  const std::string deep = "{\"a\":" + std::string(200000, '[') + std::string(200000, ']') + "}";
  EXPECT_ERROR(error_of_header(deep, 0), "nested deeper than");
  const std::string deep_meta = "{\"__metadata__\":{\"k\":{\"x\":{\"y\":1}}}}";
  EXPECT_ERROR(error_of_header(deep_meta, 0), "nested deeper than");
  // A duplicate name would make the file mean two things.
  const std::string duplicate = R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},)"
                                R"("a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})";
  EXPECT_ERROR(error_of_header(duplicate, 8), "duplicate key \"a\"");
  const std::string duplicate_field = R"({"a":{"dtype":"F32","dtype":"F16","shape":[1],)"
                                      R"("data_offsets":[0,4]}})";
  EXPECT_ERROR(error_of_header(duplicate_field, 4), "duplicate key \"dtype\"");
  // A huge shape overflows no counter.
  const std::string huge = R"({"a":{"dtype":"F32","shape":[4294967296,4294967296,16],)"
                           R"("data_offsets":[0,4]}})";
  EXPECT_ERROR(error_of_header(huge, 4), "is too large");
  const std::string big_number = R"({"a":{"dtype":"F32","shape":[1e400],"data_offsets":[0,4]}})";
  EXPECT_NE(error_of_header(big_number, 4), "(no error)");
}

TEST(Safetensors, EntryFields) {
  const auto entry = [](const std::string& body) {
    return error_of_header("{\"t\":" + body + "}", 8);
  };
  EXPECT_ERROR(entry(R"({"dtype":"F128","shape":[2],"data_offsets":[0,8]})"),
               "tensor 't': unknown dtype \"F128\"");
  EXPECT_ERROR(entry(R"({"dtype":7,"shape":[2],"data_offsets":[0,8]})"), "dtype must be a string");
  EXPECT_ERROR(entry(R"({"dtype":"F32","data_offsets":[0,8]})"),
               "tensor 't': missing field \"shape\"");
  EXPECT_ERROR(entry(R"({"dtype":"F32","shape":[2],"data_offsets":[0,8],"extra":1})"),
               "tensor 't': unknown field \"extra\"");
  EXPECT_ERROR(entry(R"({"dtype":"F32","shape":[-2],"data_offsets":[0,8]})"),
               "shape[0] is negative");
  EXPECT_ERROR(entry(R"({"dtype":"F32","shape":[2.5],"data_offsets":[0,8]})"),
               "shape[0] must be a non-negative integer");
  EXPECT_ERROR(entry(R"({"dtype":"F32","shape":2,"data_offsets":[0,8]})"),
               "shape must be an array");
  EXPECT_ERROR(entry(R"({"dtype":"F32","shape":[1,1,1,1,1,1,1,1,2],"data_offsets":[0,8]})"),
               "rank 9 exceeds 8");
  EXPECT_ERROR(entry(R"({"dtype":"F32","shape":[2],"data_offsets":[0]})"),
               "data_offsets must be [begin, end]");
  EXPECT_ERROR(entry(R"({"dtype":"F32","shape":[2],"data_offsets":[-1,8]})"),
               "data_offsets[0] is negative");
  EXPECT_ERROR(entry(R"({"dtype":"F32","shape":[2],"data_offsets":[8,0]})"),
               "end before they begin");
  EXPECT_ERROR(entry(R"({"dtype":"F32","shape":[3],"data_offsets":[0,8]})"),
               "hold 8 bytes but F32 [3] needs 12");
  EXPECT_ERROR(entry(R"({"dtype":"F64","shape":[2],"data_offsets":[0,16]})"),
               "lie outside the data section of 8 bytes");
  EXPECT_ERROR(error_of_header(R"({"":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})", 8),
               "empty name");
}

// Found with model_file_fuzz's invariant (element_count x dtype size = byte range): the count
// was checked as a uint64 product, so [2^62, 2, 0] passed as an empty U8 tensor and
// TensorEntry::element_count's int64 product overflowed (UBSan: signed overflow). The product of
// the non-zero dimensions must fit int64 now.
TEST(Safetensors, ShapeProductFitsInt64EvenWhenEmpty) {
  EXPECT_ERROR(
      error_of_header(
          R"({"t":{"dtype":"U8","shape":[4611686018427387904,2,0],"data_offsets":[0,0]}})", 0),
      "tensor 't': shape [4611686018427387904, 2, 0] is too large");
  EXPECT_ERROR(
      error_of_header(
          R"({"t":{"dtype":"BOOL","shape":[9223372036854775807,2],"data_offsets":[0,0]}})", 0),
      "is too large");
  // Empty tensors with large (fitting) dimensions are still fine.
  const SafetensorsFile file = SafetensorsFile::parse(
      raw_file(R"({"t":{"dtype":"U8","shape":[4611686018427387904,0,1],"data_offsets":[0,0]}})", 0),
      "test.safetensors");
  EXPECT_EQ(file.tensors().at(0).element_count(), 0);
}

TEST(Safetensors, OffsetsTileTheDataSection) {
  EXPECT_ERROR(error_of_header(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                               R"("b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})",
                               12),
               "tensors 'a' and 'b' overlap");
  EXPECT_ERROR(error_of_header(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},)"
                               R"("b":{"dtype":"F32","shape":[1],"data_offsets":[8,12]}})",
                               12),
               "bytes 4 to 8 of the data section belong to no tensor (before 'b')");
  EXPECT_ERROR(error_of_header(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})", 12),
               "8 bytes after the last tensor");
  EXPECT_ERROR(error_of_header(R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                               R"("b":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})",
                               8),
               "overlap");
  // Out of order in the header is fine as long as the ranges tile the data.
  const auto bytes = raw_file(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[4,8]},)"
                              R"("b":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})",
                              8);
  EXPECT_EQ(error_of(bytes), "(no error)");
}

TEST(Safetensors, CorruptedBytesNeverCrash) {
  const std::vector<std::byte> bytes = serialize_safetensors(sample_tensors(), {{"m", "x"}});
  SplitMix64 rng(7);
  int rejected = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    std::vector<std::byte> copy = bytes;
    const int flips = 1 + static_cast<int>(rng.next() % 4);
    for (int f = 0; f < flips; ++f)
      copy[rng.next() % copy.size()] = static_cast<std::byte>(rng.next() & 0xFF);
    try {
      SafetensorsFile::parse(std::move(copy), "fuzz");
    } catch (const SafetensorsError&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 100);
}

TEST(Safetensors, FileErrors) {
  EXPECT_THROW(SafetensorsFile::read("/nonexistent/model.safetensors"), SafetensorsError);
  EXPECT_THROW(SafetensorsFile::read(std::filesystem::temp_directory_path()), SafetensorsError);
  const std::vector<TensorToWrite> duplicate = {f32_tensor("a", {1}, std::vector<float>{1}),
                                                f32_tensor("a", {1}, std::vector<float>{2})};
  EXPECT_THROW(serialize_safetensors(duplicate, {}), SafetensorsError);
  const std::vector<TensorToWrite> mismatched = {f32_tensor("a", {3}, std::vector<float>{1})};
  EXPECT_THROW(serialize_safetensors(mismatched, {}), SafetensorsError);
}

}  // namespace
}  // namespace cn3d
