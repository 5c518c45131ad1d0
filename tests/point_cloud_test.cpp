// The point-file reader: every malformed file is a clear error naming it.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <span>
#include <string>
#include <vector>

#include "host/io/point_cloud.h"

namespace cn3d {
namespace {

class PointFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("cn3d_points_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
            "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::filesystem::path write(const std::string& name, const std::vector<float>& values,
                              size_t extra_bytes = 0) {
    const auto path = dir_ / name;
    std::ofstream out(path, std::ios::binary);
    out.write(reinterpret_cast<const char*>(values.data()),
              static_cast<std::streamsize>(values.size() * sizeof(float)));
    for (size_t i = 0; i < extra_bytes; ++i) out.put('\0');
    return path;
  }

  static std::string error_of(const std::filesystem::path& path, int features = 4) {
    try {
      read_point_file(path, features);
    } catch (const std::runtime_error& error) {
      return error.what();
    }
    return "(no error)";
  }

  std::filesystem::path dir_;
};

TEST_F(PointFileTest, ReadsRecordsInFileOrder) {
  const auto path = write("a.bin", {1, 2, 3, 4, 5, 6, 7, 8});
  const PointCloud cloud = read_point_file(path);
  EXPECT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.values, (std::vector<float>{1, 2, 3, 4, 5, 6, 7, 8}));
}

TEST_F(PointFileTest, FiveFeatureRecords) {
  const auto path = write("five.bin", {1, 2, 3, 4, 0.5f, 5, 6, 7, 8, 0.25f});
  const PointCloud cloud = read_point_file(path, 5);
  EXPECT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.point(1)[4], 0.25f);
  EXPECT_NE(error_of(path, 4).find("not a multiple of the 16-byte"), std::string::npos);
}

TEST_F(PointFileTest, MissingFile) {
  const auto message = error_of(dir_ / "missing.bin");
  EXPECT_NE(message.find("missing.bin"), std::string::npos) << message;
  EXPECT_NE(message.find("no such file"), std::string::npos) << message;
}

TEST_F(PointFileTest, DirectoryInsteadOfFile) {
  EXPECT_NE(error_of(dir_).find("is a directory"), std::string::npos);
}

TEST_F(PointFileTest, EmptyFile) {
  EXPECT_NE(error_of(write("empty.bin", {})).find("is empty"), std::string::npos);
}

TEST_F(PointFileTest, SizeNotAMultipleOfTheRecord) {
  const auto message = error_of(write("odd.bin", {1, 2, 3, 4}, 3));
  EXPECT_NE(message.find("odd.bin"), std::string::npos) << message;
  EXPECT_NE(message.find("19 bytes is not a multiple of the 16-byte"), std::string::npos)
      << message;
}

TEST_F(PointFileTest, ExactlyTheLimitIsRead) {
  const auto path = write("limit.bin", {});
  std::filesystem::resize_file(path, kMaxPointsPerFile * 16);
  const PointCloud cloud = read_point_file(path);
  EXPECT_EQ(cloud.size(), kMaxPointsPerFile);  // zeros: finite, all kept
}

TEST_F(PointFileTest, NonFinitePointsAreDroppedAndCounted) {
  const auto path =
      write("nan.bin", {1, 2, 3, 4, std::nanf(""), 1, 1, 1, 1, 1, 1, -HUGE_VALF, 9, 9, 9, 9});
  const PointCloud cloud = read_point_file(path);
  EXPECT_EQ(cloud.size(), 2u);
  EXPECT_EQ(cloud.non_finite_dropped, 2u);
  EXPECT_EQ(cloud.point(1)[0], 9.0f);
}

TEST_F(PointFileTest, WriteThenReadRoundTrips) {
  PointCloud cloud = make_point_cloud(std::vector<float>{0.5f, -1, 2, 0.25f}, 4);
  const auto path = dir_ / "round.bin";
  write_point_file(path, cloud);
  EXPECT_EQ(read_point_file(path).values, cloud.values);
}

// Over the 8-million-point limit: rejected from the file size alone, before anything is
// allocated or read (a sparse file, so the test writes nothing of that size).
TEST_F(PointFileTest, OverThePointLimitIsRejectedBeforeReading) {
  for (const size_t points : {kMaxPointsPerFile + 1, size_t{10'000'000}}) {
    const auto path = write("huge.bin", {});
    std::filesystem::resize_file(path, points * 4 * sizeof(float));
    const std::string message = error_of(path);
    EXPECT_NE(message.find("huge.bin"), std::string::npos) << message;
    EXPECT_NE(
        message.find("holds " + std::to_string(points) + " points, more than the limit of 8000000"),
        std::string::npos)
        << message;
  }
}

// Found writing the fuzz entry point (point_cloud_fuzz tries feature counts 0..7): a count of
// 0 divided by zero in the size check; it is std::invalid_argument now, checked first.
TEST_F(PointFileTest, FeatureCountBelowThreeIsRejectedBeforeTheSizeCheck) {
  const auto path = write("a.bin", {1, 2, 3, 4});
  for (const int features : {-1, 0, 2}) {
    EXPECT_THROW(read_point_file(path, features), std::invalid_argument) << features;
    EXPECT_THROW(parse_point_data({}, features, "bytes"), std::invalid_argument) << features;
  }
}

// parse_point_data is read_point_file's rules on bytes in memory (what the fuzzer calls).
TEST(PointData, SameRulesAsTheFile) {
  const std::vector<float> values = {1, 2, 3, 4, NAN, 6, 7, 8};
  const auto bytes = std::as_bytes(std::span(values));
  const PointCloud cloud = parse_point_data(bytes, 4, "mem");
  EXPECT_EQ(cloud.values, (std::vector<float>{1, 2, 3, 4}));
  EXPECT_EQ(cloud.non_finite_dropped, 1u);
  const auto message = [](std::span<const std::byte> data) {
    try {
      parse_point_data(data, 4, "mem");
    } catch (const std::runtime_error& e) {
      return std::string(e.what());
    }
    return std::string("(no error)");
  };
  EXPECT_EQ(message({}), "point file mem: is empty");
  EXPECT_NE(message(bytes.first(30)).find("point file mem: size 30 bytes is not a multiple"),
            std::string::npos);
}

}  // namespace
}  // namespace cn3d
