// KITTI label files: parse, format, errors naming file and line.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "host/kitti/label.h"
#include "tests/support/shared_data.h"

namespace cn3d::kitti {
namespace {

TEST(KittiLabel, ParsesALabelLine) {
  const Object o = parse_line(
      "Pedestrian 0.00 0 -0.20 712.40 143.00 810.73 307.92 1.89 0.48 1.20 1.84 1.47 8.41 0.01",
      "x:1");
  EXPECT_EQ(o.type, "Pedestrian");
  EXPECT_EQ(o.occluded, 0);
  EXPECT_EQ(o.bbox[2], 810.73);  // the double nearest the text, as the devkit parses it
  EXPECT_EQ(o.dimensions[0], 1.89);
  EXPECT_EQ(o.location[2], 8.41);
  EXPECT_EQ(o.rotation_y, 0.01);
  EXPECT_FALSE(o.score.has_value());
}

TEST(KittiLabel, DetectionLineHasAScoreAndRoundTrips) {
  const std::string line =
      "Car -1.00 -1 1.55 100.00 120.00 300.00 250.00 1.50 1.60 3.90 2.00 1.60 20.00 -1.57 0.9375";
  const Object o = parse_line(line, "x:1");
  ASSERT_TRUE(o.score.has_value());
  EXPECT_EQ(*o.score, 0.9375);
  EXPECT_EQ(format_line(o), line);
}

// Issue 14: values were parsed as floats, so scores that differ beyond float precision became
// equal (and the evaluation's matching changed). They are doubles now.
TEST(KittiLabel, ValuesKeepDoublePrecision) {
  const std::string rest = "Car -1 -1 0 1 2 3 4 1 1 1 1.000000001 1 1 0 ";
  const Object a = parse_line(rest + "0.50000002", "a:1");
  const Object b = parse_line(rest + "0.50000001", "b:1");
  EXPECT_EQ(*a.score, 0.50000002);
  EXPECT_EQ(*b.score, 0.50000001);
  EXPECT_GT(*a.score, *b.score);
  EXPECT_EQ(a.location[0], 1.000000001);
}

TEST(KittiLabel, MalformedLinesNameTheirPlace) {
  try {
    parse_line("Car 0 0 0 1 2 3", "labels/7.txt:3");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("labels/7.txt:3: expected 15"), std::string::npos);
  }
  try {
    parse_line("Car 0 0 x 1 2 3 4 1 1 1 1 1 1 0", "f:2");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("f:2: alpha is not a finite number: 'x'"),
              std::string::npos);
  }
  EXPECT_THROW(parse_line("Car 0 0 nan 1 2 3 4 1 1 1 1 1 1 0", "f:1"), std::runtime_error);
  EXPECT_THROW(parse_line("Car 0 1.5 0 1 2 3 4 1 1 1 1 1 1 0", "f:1"), std::runtime_error);
  EXPECT_THROW(read_file("/nonexistent/label.txt"), std::runtime_error);
}

// Fuzzing finding (label_fuzz): format_line wrote into a 512-byte buffer and then copied the
// untruncated length out of it, so a long type name or huge finite values read past the stack.
TEST(KittiLabel, FormatLineHasNoLengthLimit) {
  Object o;
  o.type = std::string(600, 'C');
  o.truncated = 3.0e38f;
  o.alpha = -3.4e38f;
  o.bbox = {-3.4e38f, 3.4e38f, -3.4e38f, 3.4e38f};
  o.dimensions = {3.4e38f, 3.4e38f, 3.4e38f};
  o.location = {-3.4e38f, -3.4e38f, -3.4e38f};
  o.rotation_y = 3.4e38f;
  o.score = -3.4e38f;
  std::string line = format_line(o);
  EXPECT_GT(line.size(), 600u + 14 * 40);
  o.bbox[0] = -1.7e308;  // doubles reach further than floats: 309 digits before the point
  o.score = 1.7e308;
  line = format_line(o);
  EXPECT_GT(line.size(), 600u + 2 * 309 + 12 * 40);
  const Object again = parse_line(line, "round trip");
  EXPECT_EQ(again.type, o.type);
  EXPECT_EQ(again.bbox, o.bbox);
  EXPECT_EQ(again.location, o.location);
  EXPECT_EQ(again.score, o.score);
}

// Fuzzing finding (label_fuzz): a type holding a NUL byte was accepted and format_line (through
// a C string) wrote a shorter one; types are printable ASCII now.
TEST(KittiLabel, TypeMustBePrintableAscii) {
  const std::string rest = " 0 0 0 1 2 3 4 1 1 1 1 1 1 0";
  EXPECT_NO_THROW(parse_line("Person_sitting" + rest, "f:1"));
  for (const std::string& type :
       {std::string("Ca\0r", 4), std::string("Car\x01"), std::string("Ca\xb9r")}) {
    try {
      parse_line(type + rest, "f:4");
      ADD_FAILURE() << "accepted a type with byte values outside printable ASCII";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find("f:4: type contains a byte"), std::string::npos);
    }
  }
}

TEST(KittiLabel, ParseFileSplitsLinesAndNamesThem) {
  const std::string line = "Car 0 0 0 1 2 3 4 1 1 1 1 1 1 0";
  const auto objects = parse_file(line + "\r\n\n \t\r\n" + line, "labels/1.txt");
  ASSERT_EQ(objects.size(), 2u);
  EXPECT_EQ(objects[1].type, "Car");
  EXPECT_TRUE(parse_file("", "empty").empty());
  try {
    parse_file(line + "\n\nCar 0\n", "labels/2.txt");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("labels/2.txt:3: expected 15"), std::string::npos);
  }
}

TEST(KittiLabel, ReadsEveryRealLabelFile) {
  CN3D_REQUIRE_KITTI();
  size_t objects = 0;
  for (const auto& id : test::kitti_frames()) {
    const auto labels = read_file(test::kitti_dir() / "label_2" / (id + ".txt"));
    EXPECT_FALSE(labels.empty()) << id;
    for (const auto& o : labels) {
      EXPECT_FALSE(o.score.has_value());
      // Two decimals in, two decimals out: formatting a parsed line gives the line back.
      const Object again = parse_line(format_line(o), id);
      EXPECT_EQ(again.location, o.location);
      EXPECT_EQ(again.rotation_y, o.rotation_y);
    }
    objects += labels.size();
  }
  EXPECT_GT(objects, 6u);
}

}  // namespace
}  // namespace cn3d::kitti
