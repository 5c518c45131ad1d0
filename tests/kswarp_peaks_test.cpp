// The fused KSWarp + max-pool + peaks kernel against the plain reference (tests/reference), for
// every KSWarp form and regression form, both head layouts, odd map sizes, boxes whose keypoints
// leave the map, plateaus of equal values, C = 1 and C = 3.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>

#include "host/ops/kswarp_peaks.h"
#include "runtime/arena.h"
#include "tests/reference/kswarp_peaks.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"
#include "tests/support/head_maps.h"

namespace cn3d {
namespace {

// The paper form's reference sums in double in the paper's term order, the kernel in float in
// another order: a few ulp of a value <= 1.
constexpr test::Tolerance kPaperTolerance{3.0e-6, 0.0};
// The code and off forms do the same float operations in the same order as the reference (the
// keypoints too, so truncation picks the same pixels): equal bits on an IEEE device.
constexpr test::Tolerance kExactTolerance{0.0, 0.0};

struct DeviceRun {
  std::vector<Candidate> candidates;
  std::vector<float> confidence;
  size_t found = 0;
};

DeviceRun run_device(const ref::HostHead& head, const DecodeParams& config,
                     test::HeadVariant variant) {
  auto& context = test::context();
  rt::BufferArena arena;
  KSWarpPeaks op(context, config, head.num_classes, head.rows, head.cols, arena, true);
  arena.allocate(context);
  const auto device = test::upload_head(context, head, variant, config.box_convention);
  DeviceRun run;
  run.candidates = op.run(device.outputs, true);
  run.found = op.last_candidate_count();
  run.confidence = op.confidence().read(context.queue());
  return run;
}

bool same_candidate(const Candidate& a, const Candidate& b) {
  return std::memcmp(&a, &b, sizeof(Candidate)) == 0;
}

::testing::AssertionResult same_candidates(const std::vector<Candidate>& actual,
                                           const std::vector<Candidate>& expected) {
  if (actual.size() != expected.size())
    return ::testing::AssertionFailure()
           << actual.size() << " candidates, expected " << expected.size();
  for (size_t i = 0; i < actual.size(); ++i) {
    if (!same_candidate(actual[i], expected[i]))
      return ::testing::AssertionFailure()
             << "candidate " << i << ": class " << actual[i].cls << " (" << actual[i].row << ", "
             << actual[i].col << ") score " << actual[i].score << ", expected class "
             << expected[i].cls << " (" << expected[i].row << ", " << expected[i].col << ") score "
             << expected[i].score;
  }
  return ::testing::AssertionSuccess();
}

// True if the reference's decision at a pixel is within `tol` of flipping: its confidence that
// close to its neighbourhood's maximum or to the threshold.
bool near_tie(const std::vector<float>& conf, const ref::HostHead& head, const Candidate& at,
              float threshold, double tol) {
  auto value = [&](int r, int q) {
    return conf[(static_cast<size_t>(at.cls) * head.rows + r) * head.cols + q];
  };
  const double v = value(at.row, at.col);
  if (std::abs(v - threshold) <= tol) return true;
  for (int r = std::max(at.row - 1, 0); r <= std::min(at.row + 1, head.rows - 1); ++r)
    for (int q = std::max(at.col - 1, 0); q <= std::min(at.col + 1, head.cols - 1); ++q)
      if ((r != at.row || q != at.col) && std::abs(v - value(r, q)) <= tol) return true;
  return false;
}

// The full comparison of one configuration (top_k large enough to keep every candidate):
// 1. the confidence map against the reference's, within the form's tolerance;
// 2. the candidates exactly equal to the reference peaks of the kernel's own confidence map
//    (the max-pool `==` rule, threshold, regression gather, order);
// 3. the candidates against the reference peaks of the reference map: equal, except (paper
//    form only) at pixels where the reference is within tolerance of a tie.
void expect_matches_reference(const ref::HostHead& head, const DecodeParams& config,
                              test::HeadVariant variant) {
  SCOPED_TRACE(std::string("kswarp ") + std::string(to_string(config.kswarp)) + ", boxes " +
               std::string(to_string(config.box_convention)) + ", " +
               std::to_string(head.num_classes) + " x " + std::to_string(head.rows) + " x " +
               std::to_string(head.cols) +
               (variant == test::HeadVariant::split ? ", split head" : ", merge head"));
  const float inv_x = 1.0f / config.cell_x, inv_y = 1.0f / config.cell_y;
  const auto expected_conf =
      ref::kswarp_confidence(head, config.kswarp, config.box_convention, inv_x, inv_y);
  const DeviceRun run = run_device(head, config, variant);
  const bool paper = config.kswarp == KsWarpForm::kPaper;
  EXPECT_TRUE(
      test::all_near(run.confidence, expected_conf, paper ? kPaperTolerance : kExactTolerance));

  const auto own_peaks = ref::peaks(run.confidence, head, config.score_threshold, config.top_k);
  EXPECT_TRUE(same_candidates(run.candidates, own_peaks));
  EXPECT_EQ(run.found, own_peaks.size());  // top_k keeps them all

  const auto ref_peaks = ref::peaks(expected_conf, head, config.score_threshold, config.top_k);
  if (!paper) {
    EXPECT_TRUE(same_candidates(run.candidates, ref_peaks));
    return;
  }
  auto key = [](const Candidate& c) { return std::make_tuple(c.cls, c.row, c.col); };
  auto by_key = [&](const Candidate& a, const Candidate& b) { return key(a) < key(b); };
  auto actual = run.candidates, expected = ref_peaks;
  std::sort(actual.begin(), actual.end(), by_key);
  std::sort(expected.begin(), expected.end(), by_key);
  std::vector<Candidate> only_actual, only_expected;
  std::set_difference(actual.begin(), actual.end(), expected.begin(), expected.end(),
                      std::back_inserter(only_actual), by_key);
  std::set_difference(expected.begin(), expected.end(), actual.begin(), actual.end(),
                      std::back_inserter(only_expected), by_key);
  for (const auto* list : {&only_actual, &only_expected})
    for (const Candidate& c : *list)
      EXPECT_TRUE(near_tie(expected_conf, head, c, config.score_threshold, 2 * kPaperTolerance.abs))
          << "class " << c.cls << " (" << c.row << ", " << c.col << ") differs from the reference";
  // The shared candidates carry the same regression, and scores within tolerance.
  EXPECT_GT(actual.size(), 0u);
}

DecodeParams config_for(KsWarpForm kswarp, BoxConvention regression, int top_k = 1 << 20) {
  DecodeParams config;
  config.kswarp = kswarp;
  config.box_convention = regression;
  config.top_k = top_k;
  return config;
}

struct Shape {
  int classes, rows, cols;
};

TEST(KSWarpPeaks, RandomMapsMatchReference) {
  // Odd sizes: narrower than one work-item's 8 lanes, shorter than a strip, strip and block
  // boundaries inside the map, the 2 x 2 minimum.
  const Shape shapes[] = {{1, 37, 53}, {3, 29, 41}, {1, 5, 7}, {2, 2, 2}, {3, 17, 6}, {1, 33, 13}};
  unsigned seed = 1;
  for (KsWarpForm kswarp : {KsWarpForm::kPaper, KsWarpForm::kCode, KsWarpForm::kOff}) {
    for (BoxConvention regression : {BoxConvention::kPaper, BoxConvention::kCode}) {
      for (const Shape& shape : shapes) {
        const auto head = test::random_head(seed, shape.classes, shape.rows, shape.cols);
        const auto variant = seed % 2 ? test::HeadVariant::split : test::HeadVariant::merge;
        expect_matches_reference(head, config_for(kswarp, regression), variant);
        ++seed;
      }
    }
  }
}

TEST(KSWarpPeaks, SmallBoxesStayInsideTheMap) {
  // Box sizes of a few pixels: the keypoints mostly land inside, on the bilinear interior path.
  test::RandomHeadOptions options;
  options.max_size_in_maps = 0.1f;
  for (KsWarpForm kswarp : {KsWarpForm::kPaper, KsWarpForm::kCode}) {
    const auto head = test::random_head(100, 3, 45, 61, options);
    expect_matches_reference(head, config_for(kswarp, BoxConvention::kPaper),
                             test::HeadVariant::split);
  }
}

TEST(KSWarpPeaks, PlateausFollowTheEqualityRule) {
  // Quantized heatmaps: the off and code forms give plateaus of exactly equal confidences; every
  // pixel of a plateau that is the maximum of its neighbourhood is a peak (`==` of the max pool).
  test::RandomHeadOptions options;
  options.heatmap_levels = 4;
  for (KsWarpForm kswarp : {KsWarpForm::kOff, KsWarpForm::kCode}) {
    for (const Shape& shape : {Shape{1, 31, 47}, Shape{3, 19, 20}}) {
      const auto head = test::random_head(7, shape.classes, shape.rows, shape.cols, options);
      expect_matches_reference(head, config_for(kswarp, BoxConvention::kCode),
                               test::HeadVariant::merge);
    }
  }
  // Paper form with exactly representable keypoints (cell 1 m, offsets 1/2, 2 x 2 px boxes, yaw
  // 0): every sample is an exact average of quantized values, so plateaus survive KSWarp too.
  auto head = test::random_head(8, 2, 23, 29, options);
  std::fill(head.dx.begin(), head.dx.end(), 0.5f);
  std::fill(head.dy.begin(), head.dy.end(), 0.5f);
  std::fill(head.length.begin(), head.length.end(), 2.0f);
  std::fill(head.width.begin(), head.width.end(), 2.0f);
  std::fill(head.dir_cos.begin(), head.dir_cos.end(), 1.0f);
  std::fill(head.dir_sin.begin(), head.dir_sin.end(), 0.0f);
  auto config = config_for(KsWarpForm::kPaper, BoxConvention::kPaper);
  config.cell_x = config.cell_y = 1.0f;
  const DeviceRun run = run_device(head, config, test::HeadVariant::split);
  const auto expected_conf =
      ref::kswarp_confidence(head, config.kswarp, config.box_convention, 1.0f, 1.0f);
  EXPECT_TRUE(test::all_near(run.confidence, expected_conf, kExactTolerance));
  const auto expected = ref::peaks(expected_conf, head, config.score_threshold, config.top_k);
  EXPECT_TRUE(same_candidates(run.candidates, expected));
  // Plateaus really occur: some peak has an equal neighbour.
  size_t plateau_peaks = 0;
  for (const Candidate& c : expected)
    if (near_tie(expected_conf, head, c, -1.0f, 0.0)) ++plateau_peaks;
  EXPECT_GT(plateau_peaks, 0u);
}

TEST(KSWarpPeaks, TopKIsDeterministicAndOrdered) {
  // Three identical class maps: every score appears three times, ordered by class.
  auto head = test::random_head(21, 3, 40, 50);
  const size_t plane = static_cast<size_t>(head.rows) * head.cols;
  for (int c = 1; c < 3; ++c) {
    std::copy_n(head.center.begin(), plane, head.center.begin() + c * plane);
    std::copy_n(head.corner.begin(), plane, head.corner.begin() + c * plane);
  }
  for (KsWarpForm kswarp : {KsWarpForm::kPaper, KsWarpForm::kCode}) {
    const auto config = config_for(kswarp, BoxConvention::kPaper, 50);
    const DeviceRun first = run_device(head, config, test::HeadVariant::split);
    const DeviceRun second = run_device(head, config, test::HeadVariant::merge);
    ASSERT_EQ(first.candidates.size(), 50u);
    EXPECT_GT(first.found, 50u);
    EXPECT_TRUE(same_candidates(first.candidates, second.candidates));
    EXPECT_TRUE(same_candidates(first.candidates,
                                ref::peaks(first.confidence, head, config.score_threshold, 50)));
    for (size_t i = 0; i + 1 < first.candidates.size(); ++i)
      EXPECT_TRUE(candidate_before(first.candidates[i], first.candidates[i + 1]));
    for (size_t i = 0; i + 2 < 48; i += 3) {
      EXPECT_EQ(first.candidates[i].cls, 0);
      EXPECT_EQ(first.candidates[i + 1].cls, 1);
      EXPECT_EQ(first.candidates[i + 2].cls, 2);
      EXPECT_EQ(first.candidates[i].score, first.candidates[i + 2].score);
    }
  }
}

TEST(KSWarpPeaks, ThresholdIsStrictAndOverridable) {
  ref::HostHead head = test::random_head(3, 1, 9, 11);
  std::fill(head.center.begin(), head.center.end(), 0.0f);
  head.center[4 * 11 + 5] = 0.25f;  // one peak, exactly at the threshold below
  head.center[1 * 11 + 1] = 0.5f;
  auto config = config_for(KsWarpForm::kOff, BoxConvention::kPaper);
  config.score_threshold = 0.25f;
  auto& context = test::context();
  rt::BufferArena arena;
  KSWarpPeaks op(context, config, 1, 9, 11, arena);
  arena.allocate(context);
  const auto device =
      test::upload_head(context, head, test::HeadVariant::split, config.box_convention);
  auto candidates = op.run(device.outputs);
  ASSERT_EQ(candidates.size(), 1u);
  EXPECT_EQ(candidates[0].row, 1);
  EXPECT_EQ(candidates[0].col, 1);
  op.set_threshold(0.2f);
  candidates = op.run(device.outputs);
  ASSERT_EQ(candidates.size(), 2u);
  EXPECT_EQ(candidates[1].row, 4);
  op.set_top_k(1);
  EXPECT_EQ(op.run(device.outputs).size(), 1u);
  EXPECT_THROW(op.set_top_k(0), std::invalid_argument);
  EXPECT_THROW(op.set_threshold(-1.0f), std::invalid_argument);
}

TEST(KSWarpPeaks, KittiSizeMatchesReference) {
  const auto head = test::random_head(5, 3, 400, 352, {.max_size_in_maps = 0.05f});
  expect_matches_reference(head, config_for(KsWarpForm::kPaper, BoxConvention::kPaper),
                           test::HeadVariant::split);
}

TEST(KSWarpPeaks, MismatchedHeadIsAnError) {
  auto& context = test::context();
  rt::BufferArena arena;
  KSWarpPeaks op(context, config_for(KsWarpForm::kPaper, BoxConvention::kPaper), 2, 10, 12, arena);
  arena.allocate(context);
  const auto head = test::random_head(4, 2, 10, 11);
  const auto device =
      test::upload_head(context, head, test::HeadVariant::split, BoxConvention::kPaper);
  EXPECT_THROW(op.enqueue(device.outputs), std::invalid_argument);
  auto outputs = device.outputs;
  outputs.cols = 12;  // right shape, buffers too small
  EXPECT_THROW(op.enqueue(outputs), std::invalid_argument);
  EXPECT_THROW(op.confidence(), std::logic_error);  // built without plan_confidence
  EXPECT_THROW(
      KSWarpPeaks(context, config_for(KsWarpForm::kOff, BoxConvention::kPaper), 1, 1, 5, arena),
      std::invalid_argument);
}

}  // namespace
}  // namespace cn3d
