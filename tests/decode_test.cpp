// From head outputs to boxes: hand-built maps with known objects go through the device kernel and
// box decoding, for every KSWarp form, both regression forms and both head layouts, and come
// back as the boxes they were built from; plus the box formulas on their own.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "host/decode/boxes.h"
#include "host/kitti/export.h"
#include "host/ops/feature_map.h"
#include "host/ops/head.h"
#include "host/ops/kswarp_peaks.h"
#include "runtime/arena.h"
#include "tests/reference/kswarp_peaks.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"
#include "tests/support/head_maps.h"

namespace cn3d {
namespace {

constexpr double kPi = std::numbers::pi;

double angle_difference(double a, double b) { return std::abs(wrap_angle(a - b)); }

// A known object: its box in the output convention and the pixel it is regressed at.
struct Truth {
  Box box;
  int row = 0, col = 0;
  float dx = 0, dy = 0;
};

// Objects placed with sub-pixel offsets of at most 0.3, so that the pixel holding the regression
// is clearly the nearest to the center: the code and off forms score the center heatmap at the
// pixel itself, and with an offset near 1/2 a neighbour could win on its corner reads.
std::vector<Truth> objects(const DecodeParams& config, int num_classes) {
  struct Spec {
    int cls, row, col;
    float dx, dy, z, l, w, h, yaw;
  };
  std::vector<Spec> specs = {{0, 20, 24, 0.30f, 0.20f, -0.9f, 4.2f, 1.8f, 1.5f, 0.7f},
                             {0, 47, 52, 0.10f, 0.30f, -1.1f, 3.6f, 1.6f, 1.4f, -2.2f}};
  if (num_classes == 3) {
    specs.push_back({1, 15, 60, 0.15f, 0.05f, -1.0f, 0.9f, 0.7f, 1.8f, 3.0f});
    specs.push_back({2, 50, 12, 0.25f, 0.20f, -1.2f, 1.8f, 0.6f, 1.7f, -0.4f});
  }
  std::vector<Truth> truths;
  for (const Spec& s : specs) {
    Truth t;
    t.row = s.row;
    t.col = s.col;
    t.dx = s.dx;
    t.dy = s.dy;
    t.box.cls = s.cls;
    t.box.x =
        static_cast<float>((s.col + static_cast<double>(s.dx)) * config.cell_x + config.x_min);
    t.box.y =
        static_cast<float>((s.row + static_cast<double>(s.dy)) * config.cell_y + config.y_min);
    t.box.z = s.z;
    t.box.l = s.l;
    t.box.w = s.w;
    t.box.h = s.h;
    t.box.yaw = s.yaw;
    truths.push_back(t);
  }
  return truths;
}

// Heatmaps with a Gaussian blob at each object's center (center map, peak 0.9) and at each of
// its 4 BEV corners (corner map, peak 0.8), over a 0.001 background; the regression maps hold,
// at every pixel, the regression of the nearest object, in the config's regression form.
ref::HostHead hand_built_head(const std::vector<Truth>& truths, const DecodeParams& config,
                              int num_classes, int rows, int cols) {
  ref::HostHead head;
  head.num_classes = num_classes;
  head.rows = rows;
  head.cols = cols;
  const size_t plane = static_cast<size_t>(rows) * cols;
  head.center.assign(plane * num_classes, 0.001f);
  head.corner.assign(plane * num_classes, 0.001f);
  for (auto* v : {&head.dx, &head.dy, &head.z, &head.length, &head.width, &head.height,
                  &head.dir_cos, &head.dir_sin})
    v->assign(plane, 0.0f);
  auto blob = [&](std::vector<float>& map, int cls, double u, double v, double peak) {
    for (int r = 0; r < rows; ++r)
      for (int q = 0; q < cols; ++q) {
        const double d2 = (q - u) * (q - u) + (r - v) * (r - v);
        float& value = map[(static_cast<size_t>(cls) * rows + r) * cols + q];
        value = std::max(value, static_cast<float>(peak * std::exp(-d2 / 2.0)));
      }
  };
  for (const Truth& t : truths) {
    blob(head.center, t.box.cls, t.col + static_cast<double>(t.dx),
         t.row + static_cast<double>(t.dy), 0.9);
    for (const auto& corner : bev_corners(t.box))
      blob(head.corner, t.box.cls, (corner[0] - config.x_min) / config.cell_x,
           (corner[1] - config.y_min) / config.cell_y, 0.8);
  }
  for (int r = 0; r < rows; ++r) {
    for (int q = 0; q < cols; ++q) {
      const Truth* nearest = &truths[0];
      for (const Truth& t : truths)
        if (std::hypot(t.row - r, t.col - q) < std::hypot(nearest->row - r, nearest->col - q))
          nearest = &t;
      const Box& b = nearest->box;
      const size_t p = static_cast<size_t>(r) * cols + q;
      head.dx[p] = nearest->dx;
      head.dy[p] = nearest->dy;
      head.length[p] = b.l;
      head.width[p] = b.w;
      head.height[p] = b.h;
      if (config.box_convention == BoxConvention::kPaper) {
        head.z[p] = b.z;
        head.dir_cos[p] = static_cast<float>(0.9 * std::cos(b.yaw));  // tanh outputs, not unit
        head.dir_sin[p] = static_cast<float>(0.9 * std::sin(b.yaw));
      } else {
        const double r_y = -static_cast<double>(b.yaw) - kPi / 2.0;  // KITTI rotation_y
        head.z[p] = b.z - 0.5f * b.h;                                // bottom face
        head.dir_cos[p] = static_cast<float>(0.9 * std::cos(r_y));
        head.dir_sin[p] = static_cast<float>(0.9 * std::sin(r_y));
      }
    }
  }
  return head;
}

std::vector<Candidate> detect(const ref::HostHead& head, const DecodeParams& config,
                              test::HeadVariant variant) {
  auto& context = test::context();
  rt::BufferArena arena;
  KSWarpPeaks op(context, config, head.num_classes, head.rows, head.cols, arena);
  arena.allocate(context);
  const auto device = test::upload_head(context, head, variant, config.box_convention);
  return op.run(device.outputs);
}

TEST(Decode, HandBuiltPeaksDecodeToKnownBoxes) {
  constexpr int kRows = 64, kCols = 72;
  for (int num_classes : {1, 3}) {
    for (KsWarpForm kswarp : {KsWarpForm::kPaper, KsWarpForm::kCode, KsWarpForm::kOff}) {
      for (BoxConvention regression : {BoxConvention::kPaper, BoxConvention::kCode}) {
        for (auto variant : {test::HeadVariant::split, test::HeadVariant::merge}) {
          DecodeParams config;
          config.kswarp = kswarp;
          config.box_convention = regression;
          config.x_min = 2.0f;
          config.y_min = -6.0f;
          SCOPED_TRACE(std::string("C = ") + std::to_string(num_classes) + ", kswarp " +
                       std::string(to_string(kswarp)) + ", boxes " +
                       std::string(to_string(regression)) +
                       (variant == test::HeadVariant::split ? ", split" : ", merge"));
          const auto truths = objects(config, num_classes);
          const auto head = hand_built_head(truths, config, num_classes, kRows, kCols);
          const auto candidates = detect(head, config, variant);
          const auto boxes = decode_boxes(candidates, config);
          ASSERT_GE(boxes.size(), truths.size());
          const auto reference = ref::kswarp_confidence(head, kswarp, regression,
                                                        1.0f / config.cell_x, 1.0f / config.cell_y);
          // The objects are the best candidates, at their pixels, with their boxes.
          for (size_t i = 0; i < truths.size(); ++i) {
            const Truth& t = truths[i];
            const Candidate* found = nullptr;
            for (size_t j = 0; j < truths.size(); ++j)
              if (candidates[j].cls == t.box.cls && candidates[j].row == t.row &&
                  candidates[j].col == t.col)
                found = &candidates[j];
            ASSERT_NE(found, nullptr) << "object " << i << " is not among the top candidates";
            const Box b = decode_box(*found, config);
            EXPECT_NEAR(b.x, t.box.x, 1e-4);
            EXPECT_NEAR(b.y, t.box.y, 1e-4);
            EXPECT_NEAR(b.z, t.box.z, 1e-5);
            EXPECT_NEAR(b.l, t.box.l, 1e-6);
            EXPECT_NEAR(b.w, t.box.w, 1e-6);
            EXPECT_NEAR(b.h, t.box.h, 1e-6);
            EXPECT_LT(angle_difference(b.yaw, t.box.yaw), 1e-5);
            const size_t p = (static_cast<size_t>(t.box.cls) * kRows + t.row) * kCols + t.col;
            EXPECT_NEAR(found->score, reference[p], 3e-6);
            // The corners were sampled where the box puts them: a missed corner would leave
            // only the 0.001 background there.
            if (kswarp == KsWarpForm::kPaper) {
              EXPECT_GT(found->score, 0.55f);
            } else if (kswarp == KsWarpForm::kCode) {
              EXPECT_GT(found->score, 1.0f);  // center ~0.84 + corner mean
            }
          }
        }
      }
    }
  }
}

TEST(Decode, CodeYawDefectSwitchReproducesTheTrainingCodesExport) {
  DecodeParams config;
  config.box_convention = BoxConvention::kCode;
  Candidate candidate;
  const double r = 0.4;  // rotation_y the code-form head regressed
  candidate.regression[kRegCos] = static_cast<float>(std::cos(r));
  candidate.regression[kRegSin] = static_cast<float>(std::sin(r));
  candidate.regression[kRegLength] = 4.0f;
  candidate.regression[kRegWidth] = 1.7f;
  candidate.regression[kRegHeight] = 1.5f;
  const Box consistent = decode_box(candidate, config);
  EXPECT_LT(angle_difference(consistent.yaw, -r - kPi / 2.0), 1e-6);
  config.code_yaw_offset = true;
  const Box defect = decode_box(candidate, config);
  EXPECT_LT(angle_difference(defect.yaw, -r), 1e-6);
  // Exported: the consistent box gives back r itself, the defect r − π/2.
  kitti::Calib calib;
  calib.P2 << 700, 0, 600, 0, 0, 700, 180, 0, 0, 0, 1, 0;
  calib.Tr_velo_to_cam << 0, -1, 0, 0, 0, 0, -1, 0, 1, 0, 0, 0;
  const kitti::ImageSize image{1242, 375};
  EXPECT_LT(angle_difference(kitti::to_kitti_object(consistent, calib, image, "Car").rotation_y, r),
            1e-6);
  EXPECT_LT(
      angle_difference(kitti::to_kitti_object(defect, calib, image, "Car").rotation_y, r - kPi / 2),
      1e-6);
}

TEST(Decode, BoxFormulas) {
  DecodeParams config;  // KITTI: x_min 0, y_min −40, 0.2 m cells
  Candidate candidate;
  candidate.cls = 2;
  candidate.score = 0.75f;
  candidate.row = 10;
  candidate.col = 20;
  candidate.regression = {0.25f, 0.5f, -1.0f, 4.0f, 2.0f, 1.5f, 0.0f, 0.5f};
  Box box = decode_box(candidate, config);
  EXPECT_EQ(box.cls, 2);
  EXPECT_EQ(box.score, 0.75f);
  EXPECT_NEAR(box.x, 20.25 * 0.2, 1e-5);
  EXPECT_NEAR(box.y, 10.5 * 0.2 - 40.0, 1e-5);
  EXPECT_FLOAT_EQ(box.z, -1.0f);  // paper form: the center
  EXPECT_FLOAT_EQ(box.l, 4.0f);
  EXPECT_FLOAT_EQ(box.w, 2.0f);
  EXPECT_NEAR(box.yaw, kPi / 2, 1e-6);  // atan2(0.5, 0)
  EXPECT_FALSE(box.has_velocity);

  config.box_convention = BoxConvention::kCode;
  box = decode_box(candidate, config);
  EXPECT_FLOAT_EQ(box.z, -1.0f + 0.75f);  // bottom face + h/2
  // r = atan2(0.5, 0) = π/2, yaw = −r − π/2 = −π
  EXPECT_NEAR(angle_difference(box.yaw, -kPi), 0.0, 1e-6);
  EXPECT_GE(box.yaw, -static_cast<float>(kPi));
  EXPECT_LT(box.yaw, static_cast<float>(kPi));

  // Wrapping to [−π, π).
  EXPECT_NEAR(wrap_angle(kPi), -kPi, 1e-12);
  EXPECT_NEAR(wrap_angle(3 * kPi / 2), -kPi / 2, 1e-12);
  EXPECT_NEAR(wrap_angle(-3 * kPi / 2), kPi / 2, 1e-12);
  EXPECT_EQ(wrap_angle(0.5), 0.5);
}

TEST(Decode, ConfigFromTheVoxelGrid) {
  const DecodeParams config = decode_params_for_grid(VoxelGridConfig{}, 4);
  EXPECT_EQ(config.x_min, 0.0f);
  EXPECT_EQ(config.y_min, -40.0f);
  EXPECT_FLOAT_EQ(config.cell_x, 0.2f);
  EXPECT_FLOAT_EQ(config.cell_y, 0.2f);
  DecodeParams bad;
  bad.cell_x = 0.0f;
  EXPECT_THROW(bad.validate(), std::invalid_argument);

  // From a model config: its decode section and its grid.
  ModelConfig model =
      load_model_config(std::filesystem::path(CN3D_SOURCE_DIR) / "models" / "kitti-car-code.json");
  model.decode.score_threshold = 0.3f;
  model.decode.top_k = 7;
  const DecodeParams params = decode_params(model);
  EXPECT_EQ(params.kswarp, model.decode.kswarp);
  EXPECT_EQ(params.box_convention, BoxConvention::kCode);
  EXPECT_EQ(params.score_threshold, 0.3f);
  EXPECT_EQ(params.top_k, 7);
  EXPECT_EQ(params.code_yaw_offset, model.decode.code_yaw_offset);
  EXPECT_FLOAT_EQ(params.cell_x, 4 * model.voxel.voxel_size[0]);
  EXPECT_EQ(params.y_min, model.voxel.point_range[1]);
}

// The head op's outputs, wired by head_outputs(), decode like the same maps read back and run
// through the reference: the module names and channel orders line up, for both variants and
// both conventions.
TEST(Decode, HeadOpOutputsFeedTheDecoder) {
  auto& context = test::context();
  constexpr int kClasses = 2, kRows = 13, kCols = 19, kIn = 8;
  std::mt19937 rng(11);
  std::normal_distribution<float> normal(0.0f, 0.5f);
  for (HeadVariant variant : {HeadVariant::kSplit, HeadVariant::kMerge}) {
    for (BoxConvention convention : {BoxConvention::kPaper, BoxConvention::kCode}) {
      auto modules = head_module_shapes(variant, kClasses, kIn, kIn);
      for (auto& m : modules) {
        for (auto* v : {&m.hidden_weight, &m.hidden_bias, &m.out_weight, &m.out_bias}) v->clear();
        m.hidden_weight.resize(static_cast<size_t>(kIn) * kIn * 9);
        m.hidden_bias.resize(kIn);
        m.out_weight.resize(static_cast<size_t>(m.out_channels) * kIn);
        m.out_bias.resize(static_cast<size_t>(m.out_channels));
        for (auto* v : {&m.hidden_weight, &m.hidden_bias, &m.out_weight, &m.out_bias})
          for (auto& x : *v) x = normal(rng);
      }
      rt::BufferArena arena;
      Head head(context, modules, kRows, kCols, arena);
      DecodeParams params;
      params.kswarp = KsWarpForm::kPaper;
      params.box_convention = convention;
      params.score_threshold = 0.0f;
      params.top_k = 1000;
      KSWarpPeaks op(context, params, kClasses, kRows, kCols, arena, true);
      arena.allocate(context);
      const FeatureMapShape shape{kIn, kRows, kCols};
      std::vector<float> input(shape.padded_size());
      for (auto& x : input) x = normal(rng);
      rt::Buffer<float> input_buffer(context, input.size());
      input_buffer.write(context.queue(), input);
      head.run(input_buffer);
      const auto candidates = op.run(head_outputs(head, convention), true);
      const auto confidence = op.confidence().read(context.queue());

      // The same maps on the host, by meaning.
      auto read = [&](const char* name) {
        return head.output(head.module_index(name)).read(context.queue());
      };
      const size_t plane = static_cast<size_t>(kRows) * kCols;
      auto channel = [&](const std::vector<float>& v, int c) {
        return std::vector<float>(v.begin() + c * plane, v.begin() + (c + 1) * plane);
      };
      ref::HostHead host;
      host.num_classes = kClasses;
      host.rows = kRows;
      host.cols = kCols;
      host.center = read("center_pred");
      host.corner = read("corner_pred");
      const bool code = convention == BoxConvention::kCode;
      if (variant == HeadVariant::kSplit) {
        const auto xy = read("xy_pred"), dim = read("dim_pred"), dir = read("dir_pred");
        host.dx = channel(xy, 0);
        host.dy = channel(xy, 1);
        host.z = read("z_pred");
        host.length = channel(dim, code ? 1 : 0);
        host.width = channel(dim, code ? 0 : 1);
        host.height = channel(dim, 2);
        host.dir_cos = channel(dir, code ? 1 : 0);
        host.dir_sin = channel(dir, code ? 0 : 1);
      } else {
        const auto reg = read("reg_pred");
        host.dx = channel(reg, 0);
        host.dy = channel(reg, 1);
        host.z = channel(reg, 2);
        host.length = channel(reg, code ? 4 : 3);
        host.width = channel(reg, code ? 3 : 4);
        host.height = channel(reg, 5);
        host.dir_cos = channel(reg, code ? 7 : 6);
        host.dir_sin = channel(reg, code ? 6 : 7);
      }
      const auto expected = ref::kswarp_confidence(host, params.kswarp, convention,
                                                   1.0f / params.cell_x, 1.0f / params.cell_y);
      EXPECT_TRUE(test::all_near(confidence, expected, {3e-6, 0.0}));
      const auto peaks = ref::peaks(confidence, host, params.score_threshold, params.top_k);
      ASSERT_EQ(candidates.size(), peaks.size());
      for (size_t i = 0; i < peaks.size(); ++i) {
        EXPECT_EQ(candidates[i].row, peaks[i].row);
        EXPECT_EQ(candidates[i].col, peaks[i].col);
        EXPECT_EQ(candidates[i].regression, peaks[i].regression);
      }
    }
  }
}

}  // namespace
}  // namespace cn3d
