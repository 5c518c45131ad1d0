// KITTI calib parsing and the LiDAR box <-> camera label conversion: the round trip of every
// ground-truth label of the shared frames, the 2D boxes against the labels', the training code's
// filters, the calib file's error cases, and the crop to the image (velodyne_reduced).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>

#include "host/io/point_cloud.h"
#include "host/kitti/calib.h"
#include "host/kitti/export.h"
#include "host/kitti/label.h"
#include "tests/support/shared_data.h"

namespace cn3d {
namespace {

constexpr double kPi = std::numbers::pi;

const char* kCalibText =
    "P0: 7.070493e+02 0 6.040814e+02 0 0 7.070493e+02 1.805066e+02 0 0 0 1 0\n"
    "P2: 7.070493e+02 0 6.040814e+02 4.575831e+01 0 7.070493e+02 1.805066e+02 -3.454157e-01 0 0 "
    "1 4.981016e-03\n"
    "R0_rect: 9.999128e-01 1.009263e-02 -8.511932e-03 -1.012729e-02 9.999406e-01 -4.037671e-03 "
    "8.470675e-03 4.123522e-03 9.999556e-01\n"
    "Tr_velo_to_cam: 6.927964e-03 -9.999722e-01 -2.757829e-03 -2.457729e-02 -1.162982e-03 "
    "2.749836e-03 -9.999955e-01 -6.127237e-02 9.999753e-01 6.931141e-03 -1.143899e-03 "
    "-3.321029e-01\n"
    "Tr_imu_to_velo: 1 0 0 0 0 1 0 0 0 0 1 0\n";

std::string error_of(const std::string& text) {
  try {
    kitti::parse_calib(text, "calib file test.txt");
  } catch (const std::runtime_error& error) {
    return error.what();
  }
  return "no error";
}

std::string replace_line(std::string text, const std::string& key, const std::string& line) {
  const size_t start = text.find(key + ":");
  const size_t end = text.find('\n', start);
  return text.replace(start, end - start, line);
}

TEST(KittiCalib, ParsesTheMatrices) {
  const auto calib = kitti::parse_calib(kCalibText, "test");
  EXPECT_DOUBLE_EQ(calib.P2(0, 0), 707.0493);
  EXPECT_DOUBLE_EQ(calib.P2(0, 3), 45.75831);
  EXPECT_DOUBLE_EQ(calib.P2(2, 3), 4.981016e-03);
  EXPECT_DOUBLE_EQ(calib.R0_rect(1, 2), -4.037671e-03);
  EXPECT_DOUBLE_EQ(calib.Tr_velo_to_cam(2, 0), 9.999753e-01);
  EXPECT_DOUBLE_EQ(calib.Tr_velo_to_cam(2, 3), -3.321029e-01);
  // A point and back.
  const Eigen::Vector3d lidar(12.5, -3.25, -1.0);
  EXPECT_LT((calib.rect_to_lidar(calib.lidar_to_rect(lidar)) - lidar).norm(), 1e-12);
  // Forward 10 m in the LiDAR frame is about 10 m deep in the camera.
  EXPECT_NEAR(calib.lidar_to_rect({10, 0, 0}).z(), 10.0, 0.4);
}

TEST(KittiCalib, MalformedFilesNameFileAndKey) {
  const std::string text = kCalibText;
  auto expect_error = [](const std::string& message, const std::string& key,
                         const std::string& what) {
    EXPECT_NE(message.find("test.txt"), std::string::npos) << message;
    EXPECT_NE(message.find(key), std::string::npos) << message;
    EXPECT_NE(message.find(what), std::string::npos) << message;
  };
  expect_error(error_of(replace_line(text, "P2", "")), "'P2'", "missing");
  expect_error(error_of(replace_line(text, "R0_rect", "R0_rect: 1 0 0 0 1 0 0 0")), "'R0_rect'",
               "8 values, expected 9");
  expect_error(error_of(replace_line(text, "Tr_velo_to_cam",
                                     "Tr_velo_to_cam: 1 0 0 0 0 1 0 0 0 "
                                     "0 1 zero")),
               "'Tr_velo_to_cam'", "not a finite number: 'zero'");
  expect_error(error_of(replace_line(text, "P2", "P2: 1 0 0 0 0 1 0 0 0 0 1 nan")), "'P2'",
               "not a finite number");
  expect_error(error_of(text + "P2: 1 0 0 0 0 1 0 0 0 0 1 0\n"), "'P2'", "twice");
  expect_error(error_of(replace_line(text, "R0_rect", "R0_rect 1 0 0 0 1 0 0 0 1")), "test.txt",
               "expected 'KEY: values'");
  expect_error(error_of(replace_line(text, "R0_rect", "R0_rect: 0 0 0 0 0 0 0 0 0")), "test.txt",
               "singular");
  try {
    kitti::read_calib("/nonexistent/calib.txt");
    ADD_FAILURE() << "a missing file must throw";
  } catch (const std::runtime_error& error) {
    EXPECT_NE(std::string(error.what()).find("/nonexistent/calib.txt"), std::string::npos);
  }
}

// Found by calib_fuzz (2026-12-22): a Tr_velo_to_cam whose rotation has a zero row, with an
// entry of 5e9, is singular, but the 4x4 determinant rounds to more than 1e-9; rect_to_lidar then
// returned inf. The transform's condition number is checked now.
TEST(KittiCalib, SingularTransformWithLargeEntriesIsRejected) {
  const std::string message = error_of(
      replace_line(kCalibText, "Tr_velo_to_cam", "Tr_velo_to_cam: 0 -1 0 0.01 5e9 0 7 1 0 0 0 1"));
  EXPECT_NE(message.find("singular"), std::string::npos) << message;
}

// Found with calib_fuzz's invariant (an accepted calib maps a point to LiDAR and back finitely):
// values of 1e300 passed, the 4x4 determinant overflowed to inf (not "< 1e-9", so not singular)
// and rect_to_lidar returned NaN. Values over 1e12 in magnitude are rejected now.
TEST(KittiCalib, HugeValuesAreRejected) {
  const std::string text = kCalibText;
  const std::string message = error_of(
      replace_line(text, "Tr_velo_to_cam", "Tr_velo_to_cam: 1e300 0 0 0 0 1e300 0 0 0 0 1e300 0"));
  EXPECT_NE(message.find("'Tr_velo_to_cam' value 1 is out of range"), std::string::npos) << message;
  EXPECT_NE(error_of(replace_line(text, "P2", "P2: 7e2 0 6e2 -2e12 0 7e2 2e2 0 0 0 1 0"))
                .find("'P2' value 4 is out of range"),
            std::string::npos);
  // The largest values allowed still give finite transforms both ways.
  const kitti::Calib calib = kitti::parse_calib(
      replace_line(text, "Tr_velo_to_cam", "Tr_velo_to_cam: 1e12 0 0 1e12 0 1e12 0 0 0 0 1e12 0"),
      "test.txt");
  EXPECT_TRUE(calib.rect_to_lidar(calib.lidar_to_rect({10, -2, 0.5})).allFinite());
}

TEST(KittiCalib, ReadsImageSizes) {
  const auto path = std::filesystem::temp_directory_path() / "cn3d_image_sizes_test.txt";
  {
    std::ofstream out(path);
    out << "000000 1224 370\n\n000001 1242 375\n";
  }
  const auto sizes = kitti::read_image_sizes(path);
  ASSERT_EQ(sizes.size(), 2u);
  EXPECT_EQ(sizes.at("000000").width, 1224);
  EXPECT_EQ(sizes.at("000001").height, 375);
  {
    std::ofstream out(path);
    out << "000000 1224 wide\n";
  }
  EXPECT_THROW(kitti::read_image_sizes(path), std::runtime_error);
  std::filesystem::remove(path);
}

// crop_to_image makes velodyne_reduced from velodyne exactly, on every shared frame.
TEST(KittiExport, CropToImageMakesTheReducedClouds) {
  CN3D_REQUIRE_KITTI();
  const auto dir = test::kitti_dir();
  const auto sizes = kitti::read_image_sizes(dir / "image_sizes.txt");
  for (const auto& id : test::kitti_frames()) {
    SCOPED_TRACE("frame " + id);
    const PointCloud full = read_point_file(dir / "velodyne" / (id + ".bin"));
    const PointCloud reduced = read_point_file(dir / "velodyne_reduced" / (id + ".bin"));
    const PointCloud cropped =
        kitti::crop_to_image(full, kitti::read_calib(dir / "calib" / (id + ".txt")), sizes.at(id));
    EXPECT_EQ(cropped.size(), reduced.size());
    EXPECT_TRUE(cropped.values == reduced.values);
  }
}

TEST(KittiExport, GroundTruthRoundTrip) {
  CN3D_REQUIRE_KITTI();
  const auto dir = test::kitti_dir();
  const auto sizes = kitti::read_image_sizes(dir / "image_sizes.txt");
  size_t objects = 0, compared_2d = 0;
  double worst_location = 0, worst_rotation = 0, worst_2d = 0, worst_alpha = 0;
  double worst_person_width = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir / "label_2")) {
    const std::string id = entry.path().stem().string();
    SCOPED_TRACE("frame " + id);
    const auto calib = kitti::read_calib(dir / "calib" / (id + ".txt"));
    const kitti::ImageSize image = sizes.at(id);
    for (const auto& label : kitti::read_file(entry.path())) {
      if (label.type == "DontCare") continue;
      ++objects;
      const Box box = kitti::from_kitti_object(label, calib);
      const kitti::Object back = kitti::to_kitti_object(box, calib, image, label.type);
      for (int i = 0; i < 3; ++i) {
        EXPECT_NEAR(back.location[i], label.location[i], 1e-4) << label.type;
        EXPECT_NEAR(back.dimensions[i], label.dimensions[i], 1e-4) << label.type;
        worst_location = std::max(
            worst_location, static_cast<double>(std::abs(back.location[i] - label.location[i])));
      }
      const double rotation = std::abs(wrap_angle(back.rotation_y - label.rotation_y));
      EXPECT_LT(rotation, 1e-4) << label.type;
      worst_rotation = std::max(worst_rotation, rotation);
      EXPECT_GE(back.rotation_y, -static_cast<float>(kPi));
      EXPECT_LT(back.rotation_y, static_cast<float>(kPi));
      // alpha from the LiDAR center's bearing (spec §5) against KITTI's camera-center alpha:
      // the two bearings differ by the camera's offset from the LiDAR (~0.3 m).
      const double alpha = std::abs(wrap_angle(back.alpha - label.alpha));
      worst_alpha = std::max(worst_alpha, alpha);
      EXPECT_LT(alpha, 0.05) << label.type << " at " << label.location[2] << " m";
      EXPECT_EQ(back.score, box.score);
      if (label.truncated == 0.0f) {
        ++compared_2d;
        // Top and bottom within a pixel for every class. Left and right too, except for people:
        // KITTI annotates the 2D box on the image silhouette, and a walking person's 3D box
        // (arm and leg swing included) projects wider than the body at the box's front face.
        // On frames 000000-000005, where the bounds were measured, the projection contains the
        // label's box and is at most 15 px wider; other frames go beyond both (35 px wider on
        // 000028, the label 4.7 px outside on 000076), so on every frame only the label box's
        // horizontal centre must lie inside the projection.
        const bool person = label.type == "Pedestrian" || label.type == "Person_sitting";
        const bool measured_frame = id <= "000005";
        for (int i = 0; i < 4; ++i) {
          const double diff = std::abs(back.bbox[i] - label.bbox[i]);
          if (person && (i == 0 || i == 2)) {
            worst_person_width = std::max(worst_person_width, diff);
            if (measured_frame) {
              EXPECT_LT(i == 0 ? back.bbox[0] - label.bbox[0] : label.bbox[2] - back.bbox[2], 1.0);
              EXPECT_LT(diff, 15.0) << label.type << " bbox " << i;
            }
            continue;
          }
          EXPECT_NEAR(back.bbox[i], label.bbox[i], 1.0) << label.type << " bbox " << i;
          worst_2d = std::max(worst_2d, diff);
        }
        if (person) {
          const double centre = 0.5 * (label.bbox[0] + label.bbox[2]);
          EXPECT_GT(centre, back.bbox[0]) << label.type;
          EXPECT_LT(centre, back.bbox[2]) << label.type;
        }
      }
    }
  }
  EXPECT_GE(objects, 10u);
  EXPECT_GE(compared_2d, 10u);
  std::cout << "[ round    ] " << objects << " objects, " << compared_2d
            << " 2D boxes compared; worst location " << worst_location << " m, rotation_y "
            << worst_rotation << " rad, 2D box " << worst_2d << " px (people's left/right "
            << worst_person_width << " px), alpha " << worst_alpha << " rad\n";
}

kitti::Calib simple_calib() {
  // Camera at the LiDAR origin looking along +x: x_cam = −y, y_cam = −z, z_cam = x.
  kitti::Calib calib;
  calib.P2 << 700, 0, 600, 0, 0, 700, 180, 0, 0, 0, 1, 0;
  calib.Tr_velo_to_cam << 0, -1, 0, 0, 0, 0, -1, 0, 1, 0, 0, 0;
  return calib;
}

Box car(float x, float y, float z = -1.0f) {
  Box box;
  box.x = x;
  box.y = y;
  box.z = z;
  box.l = 4.0f;
  box.w = 1.8f;
  box.h = 1.5f;
  box.yaw = 0.3f;
  box.score = 0.8f;
  return box;
}

TEST(KittiExport, ImageBoxProjectsClipsAndHandlesPointsBehindTheCamera) {
  const auto calib = simple_calib();
  const kitti::ImageSize image{1200, 360};
  // A box straight ahead: symmetric about the principal point column when yaw is 0.
  Box ahead = car(20.0f, 0.0f);
  ahead.yaw = 0.0f;
  const auto box2d = kitti::image_box(ahead, calib, image);
  ASSERT_TRUE(box2d);
  EXPECT_NEAR(((*box2d)[0] + (*box2d)[2]) / 2.0, 600.0, 1e-5);
  // Nearest face at 18 m, half width 0.9 m: 600 ± 700 · 0.9 / 18.
  EXPECT_NEAR((*box2d)[0], 600.0 - 700.0 * 0.9 / 18.0, 1e-5);  // float box sizes
  // Partly behind the camera: clipped at the near plane, then to the image.
  const auto straddling = kitti::image_box(car(0.5f, 0.0f), calib, image);
  ASSERT_TRUE(straddling);
  EXPECT_EQ((*straddling)[0], 0.0);
  EXPECT_EQ((*straddling)[2], 1199.0);
  // Wholly behind: no 2D box.
  EXPECT_FALSE(kitti::image_box(car(-10.0f, 0.0f), calib, image));
}

TEST(KittiExport, TrainingCodeFilters) {
  const auto calib = simple_calib();
  const kitti::ImageSize image{1200, 360};
  const std::vector<std::string> names = {"Car"};
  const std::vector<Box> boxes = {car(20.0f, 0.0f),         // kept
                                  car(-10.0f, 0.0f),        // behind the camera
                                  car(20.0f, 60.0f),        // beside the image, outside y range
                                  car(75.0f, 0.0f),         // beyond x_max
                                  car(20.0f, 0.0f, 1.0f)};  // bottom above z_max (0)
  kitti::ExportOptions options;
  EXPECT_EQ(kitti::export_boxes(boxes, calib, image, names, options).size(), boxes.size());
  options.training_code_filters = true;
  const auto kept = kitti::export_boxes(boxes, calib, image, names, options);
  ASSERT_EQ(kept.size(), 1u);
  EXPECT_EQ(kept[0].type, "Car");
  EXPECT_EQ(*kept[0].score, 0.8f);  // the box's float score, widened
  EXPECT_EQ(kept[0].truncated, -1.0f);
  // Written and read back as a 16-column result line.
  const auto parsed = kitti::parse_line(kitti::format_line(kept[0]), "line");
  EXPECT_NEAR(parsed.rotation_y, kept[0].rotation_y, 0.005);
  EXPECT_TRUE(parsed.score);
  Box unnamed = car(20.0f, 0.0f);
  unnamed.cls = 1;
  EXPECT_THROW(kitti::export_boxes(std::vector<Box>{unnamed}, calib, image, names),
               std::out_of_range);
}

}  // namespace
}  // namespace cn3d
