// KITTI AP: score thresholds, interpolation, AP|R11 and AP|R40, and each of the devkit's rules
// (ignored ground truth, neighbouring classes, small detections, DontCare regions, strict
// overlap), on scenes whose results are worked out by hand in the comments.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <string>

#include "host/eval/kitti_eval.h"
#include "host/eval/report.h"
#include "tests/support/shared_data.h"

namespace cn3d::eval {
namespace {

constexpr double kPi = std::numbers::pi;

// An object with a 2D box and a 3D box; defaults make an easy Car (50 px high, visible, not
// truncated, 4 x 1.6 x 1.5 m).
struct Spec {
  std::string type = "Car";
  std::array<double, 4> bbox{100, 100, 200, 150};
  std::array<double, 3> location{0, 1.5, 20};
  std::array<double, 3> dimensions{1.5, 1.6, 4.0};
  double ry = 0.0;
  double alpha = 0.0;
  int occluded = 0;
  double truncated = 0.0;
};

kitti::Object object(const Spec& s) {
  kitti::Object o;
  o.type = s.type;
  o.bbox = s.bbox;
  o.location = s.location;
  o.dimensions = s.dimensions;
  o.rotation_y = s.ry;
  o.alpha = s.alpha;
  o.occluded = s.occluded;
  o.truncated = s.truncated;
  return o;
}

kitti::Object detection(kitti::Object o, double score) {
  o.score = score;
  o.occluded = -1;
  o.truncated = -1;
  return o;
}

// The i-th object of a frame, placed apart from the others in the image and on the ground.
Spec placed(int i, std::string type = "Car") {
  Spec s;
  s.type = std::move(type);
  const double left = 10.0 + 120.0 * static_cast<double>(i);
  s.bbox = {left, 100, left + 100, 150};
  s.location = {-20.0 + 8.0 * static_cast<double>(i), 1.5, 25};
  if (s.type == "Pedestrian" || s.type == "Cyclist" || s.type == "Person_sitting")
    s.dimensions = {1.7, 0.6, s.type == "Cyclist" ? 1.8 : 0.8};
  return s;
}

const Curve& curve(const Result& r, size_t cls, Metric m, int difficulty, size_t set = 0) {
  return r.classes.at(cls)
      .sets.at(set)
      .curves.at(static_cast<size_t>(m))
      .at(static_cast<size_t>(difficulty));
}

// `count` frames with one easy Car each and its detection (score falling with the index).
std::vector<Frame> one_car_per_frame(int count) {
  std::vector<Frame> frames;
  for (int i = 0; i < count; ++i) {
    Frame f;
    f.id = std::to_string(i);
    Spec s = placed(i % 5);
    s.ry = 0.1 * static_cast<double>(i % 7);
    s.alpha = s.ry - 0.2;
    f.ground_truth.push_back(object(s));
    f.detections.push_back(detection(object(s), 0.99 - 0.01 * static_cast<double>(i)));
    frames.push_back(std::move(f));
  }
  return frames;
}

TEST(EvalThresholds, FollowTheRecallSteps) {
  // Fewer valid objects than recall steps: every true positive is a threshold.
  EXPECT_EQ(score_thresholds({0.2, 0.9, 0.5}, 3), (std::vector<double>{0.9, 0.5, 0.2}));
  EXPECT_EQ(score_thresholds({0.7}, 1), (std::vector<double>{0.7}));
  EXPECT_TRUE(score_thresholds({}, 10).empty());
  // 41 of 41 found: each step of 1/41 lags the 1/40 grid, all 41 are kept.
  std::vector<double> scores;
  for (int i = 0; i < 41; ++i) scores.push_back(1.0 - i / 100.0);
  EXPECT_EQ(score_thresholds(scores, 41).size(), 41u);
  // 50 of 50: recalls 0.02, 0.04, ..; by hand the 8th score (recall 0.16, the step being 0.175)
  // is skipped for the 9th (0.18), and 41 thresholds remain, the last one the lowest score.
  scores.clear();
  for (int i = 0; i < 50; ++i) scores.push_back(100.0 - i);
  const auto t = score_thresholds(scores, 50);
  ASSERT_EQ(t.size(), 41u);
  EXPECT_EQ(t[6], 94.0);
  EXPECT_EQ(t[7], 92.0);
  EXPECT_EQ(t.back(), 51.0);
  // 10 of 73 found (recall steps of 1/73 against the 1/40 grid, no ties): worked through step
  // by step, the 3rd, 6th and 8th scores are skipped, and the last is always kept.
  scores = {1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1};
  EXPECT_EQ(score_thresholds(scores, 73), (std::vector<double>{1.0, 0.9, 0.7, 0.6, 0.4, 0.2, 0.1}));
}

TEST(EvalAveragePrecision, ElevenAndFortyRecallPositions) {
  std::vector<double> p(41, 1.0);
  EXPECT_DOUBLE_EQ(average_precision_r11(p), 100.0);
  EXPECT_DOUBLE_EQ(average_precision_r40(p), 100.0);
  // Precision only at recall 0: R11 counts it (1/11), R40 starts at 1/40 and does not.
  p.assign(41, 0.0);
  p[0] = 1.0;
  EXPECT_DOUBLE_EQ(average_precision_r11(p), 100.0 / 11.0);
  EXPECT_DOUBLE_EQ(average_precision_r40(p), 0.0);
  p.assign(41, 0.5);
  p[40] = 0.0;
  EXPECT_DOUBLE_EQ(average_precision_r11(p), 50.0 * 10.0 / 11.0);
  EXPECT_DOUBLE_EQ(average_precision_r40(p), 50.0 * 39.0 / 40.0);
}

// A mixed scene: per frame an easy Car, Pedestrian and Cyclist, and in turn a moderate (small)
// Car, an occluded Pedestrian, a truncated Cyclist, a Van, a Person_sitting, a Truck, a
// DontCare region and an unknown-occlusion Car that no difficulty evaluates.
std::vector<Frame> mixed_scene(int count) {
  std::vector<Frame> frames;
  for (int i = 0; i < count; ++i) {
    Frame f;
    f.id = std::to_string(i);
    std::vector<Spec> specs = {placed(0, "Car"), placed(1, "Pedestrian"), placed(2, "Cyclist")};
    Spec extra =
        placed(3, std::vector<std::string>{"Car", "Pedestrian", "Cyclist", "Van", "Person_sitting",
                                           "Truck", "DontCare", "Car"}[static_cast<size_t>(i % 8)]);
    if (i % 8 == 0) extra.bbox[3] = extra.bbox[1] + 30;  // 30 px: moderate and hard only
    if (i % 8 == 1) extra.occluded = 1;
    if (i % 8 == 2) extra.truncated = 0.4;
    if (i % 8 == 7) extra.occluded = 3;
    specs.push_back(extra);
    for (size_t k = 0; k < specs.size(); ++k) {
      specs[k].ry = 0.3 * static_cast<double>((i + static_cast<int>(k)) % 9) - 1.2;
      specs[k].alpha = specs[k].ry + 0.1;
      f.ground_truth.push_back(object(specs[k]));
      if (specs[k].type != "DontCare")
        f.detections.push_back(detection(object(specs[k]), 0.5 + 0.001 * static_cast<double>(i)));
    }
    frames.push_back(std::move(f));
  }
  return frames;
}

TEST(EvalAp, GroundTruthAsDetectionsGivesOneHundredEverywhere) {
  // 48 frames: at least 48 valid objects per class and difficulty, so 41 recall steps are filled.
  const Result r = evaluate(mixed_scene(48), {"Car", "Pedestrian", "Cyclist"});
  ASSERT_TRUE(r.aos);
  for (size_t c = 0; c < 3; ++c)
    for (size_t set = 0; set < 2; ++set)
      for (int m = 0; m < kNumMetrics; ++m)
        for (int d = 0; d < kNumDifficulties; ++d) {
          const Curve& k = curve(r, c, static_cast<Metric>(m), d, set);
          SCOPED_TRACE(r.classes[c].spec.name + " " + metric_name(static_cast<Metric>(m)) + " " +
                       difficulty_name(d));
          EXPECT_GE(k.num_ground_truth, 48);
          EXPECT_EQ(k.thresholds.size(), 41u);
          EXPECT_DOUBLE_EQ(k.ap_r11, 100.0);
          EXPECT_DOUBLE_EQ(k.ap_r40, 100.0);
          EXPECT_DOUBLE_EQ(k.ap_r40_ceiling, 100.0);
          EXPECT_DOUBLE_EQ(k.ap_r40_by_recall, 100.0);
          EXPECT_EQ(k.fp.back(), 0);
          EXPECT_EQ(k.fn.back(), 0);
          if (m == 0) {
            EXPECT_NEAR(k.aos_r11, 100.0, 1e-9);
            EXPECT_NEAR(k.aos_r40, 100.0, 1e-9);
          }
        }
  // Easy: the one easy object per frame; moderate adds the small Car (6 frames) and the occluded
  // Pedestrian (6); hard adds the truncated Cyclist (6). The Van, Person_sitting, Truck and the
  // occlusion-3 Car are never counted.
  EXPECT_EQ(curve(r, 0, Metric::kImage, 0).num_ground_truth, 48);
  EXPECT_EQ(curve(r, 0, Metric::kImage, 1).num_ground_truth, 54);
  EXPECT_EQ(curve(r, 1, Metric::kImage, 1).num_ground_truth, 54);
  EXPECT_EQ(curve(r, 2, Metric::kImage, 1).num_ground_truth, 48);
  EXPECT_EQ(curve(r, 2, Metric::kImage, 2).num_ground_truth, 54);
}

TEST(EvalAp, OneBoxRemoved) {
  // 41 Cars, 40 found: 40 thresholds, interpolated precision 1 at recall positions 0..39/40 and
  // 0 at 40/40. R40 = 39/40, R11 = 10/11 (positions 0, 4, .., 36).
  auto frames = one_car_per_frame(41);
  frames[17].detections.clear();
  const Result r = evaluate(frames, {"Car"});
  for (size_t set = 0; set < 2; ++set)
    for (int m = 0; m < kNumMetrics; ++m)
      for (int d = 0; d < kNumDifficulties; ++d) {
        const Curve& k = curve(r, 0, static_cast<Metric>(m), d, set);
        EXPECT_EQ(k.num_ground_truth, 41);
        EXPECT_EQ(k.thresholds.size(), 40u);
        EXPECT_EQ(k.fn.back(), 1);
        EXPECT_DOUBLE_EQ(k.ap_r40, 97.5);
        EXPECT_DOUBLE_EQ(k.ap_r11, 1000.0 / 11.0);
        // Recall 40/41 reaches positions 1/40 .. 39/40: the same 97.5 at the true positions.
        EXPECT_DOUBLE_EQ(k.ap_r40_by_recall, 97.5);
      }
}

// Fewer than 41 valid objects: the devkit's thresholds stop after n true positives, each worth
// 1/40 of recall, so a perfect detector of 13 Cars scores (13 - 1) / 40 = 30 (the shipped
// model's 8 validation frames hold 13 moderate Cars), while at the true recall positions it
// scores 100.
TEST(EvalSmallSets, DevkitCeilingAndTrueRecallPositions) {
  const Result perfect = evaluate(one_car_per_frame(13), {"Car"});
  const Curve& p = curve(perfect, 0, Metric::k3d, 1);
  EXPECT_EQ(p.num_ground_truth, 13);
  EXPECT_DOUBLE_EQ(p.ap_r40, 30.0);
  EXPECT_DOUBLE_EQ(p.ap_r40_ceiling, 30.0);
  EXPECT_DOUBLE_EQ(p.ap_r40_by_recall, 100.0);
  EXPECT_DOUBLE_EQ(ap_r40_ceiling(1), 0.0);
  EXPECT_DOUBLE_EQ(ap_r40_ceiling(40), 97.5);
  EXPECT_DOUBLE_EQ(ap_r40_ceiling(41), 100.0);
  EXPECT_DOUBLE_EQ(ap_r40_ceiling(500), 100.0);

  // 4 Cars; by score: TP 0.99, FP 0.985, TP 0.98, TP 0.97, FP 0.5; the 4th Car missed. At the
  // true-positive scores: recall 1/4 precision 1, recall 2/4 precision 2/3, recall 3/4 precision
  // 3/4. True positions: 1/40..10/40 best precision 1, 11/40..30/40 3/4, 31/40..40/40 none:
  // (10 + 20 * 0.75) / 40 = 62.5. The devkit: interpolated [1, 3/4, 3/4, 0, ..] counted from
  // index 1, (0.75 + 0.75) / 40 = 3.75, of a ceiling of 7.5.
  auto frames = one_car_per_frame(4);
  frames[3].detections.clear();
  frames[0].detections.push_back(detection(object(placed(3)), 0.985));
  frames[1].detections.push_back(detection(object(placed(4)), 0.5));
  frames[0].detections[0].score = 0.99;
  frames[1].detections[0].score = 0.98;
  frames[2].detections[0].score = 0.97;
  const Result r = evaluate(frames, {"Car"});
  for (int m = 0; m < kNumMetrics; ++m) {
    const Curve& k = curve(r, 0, static_cast<Metric>(m), 0);
    SCOPED_TRACE(metric_name(static_cast<Metric>(m)));
    EXPECT_EQ(k.num_ground_truth, 4);
    EXPECT_DOUBLE_EQ(k.ap_r40_by_recall, 62.5);
    EXPECT_DOUBLE_EQ(k.ap_r40, 3.75);
    EXPECT_DOUBLE_EQ(k.ap_r40_ceiling, 7.5);
  }
}

TEST(EvalAp, OneBoxShiftedInThreeD) {
  // The best-scoring detection moved 1 m along its 4 m length: BEV and 3D IoU 3/5, under 0.7
  // (official set: a false positive and a miss), over 0.5 (loose set: found). Its 2D box is kept.
  // Official BEV/3D: 40 true positives of 41 give 40 thresholds; at threshold i there are i + 1
  // true positives and the 1 false positive, precision (i + 1)/(i + 2), interpolated to 40/41 at
  // positions 0..39. R40 = 39/40 * 40/41 = 39/41; R11 = 10/11 * 40/41.
  auto frames = one_car_per_frame(41);
  auto& moved = frames[0].detections[0];
  moved.location[0] += std::cos(moved.rotation_y);
  moved.location[2] -= std::sin(moved.rotation_y);
  const Result r = evaluate(frames, {"Car"});
  for (int d = 0; d < kNumDifficulties; ++d) {
    for (const Metric m : {Metric::kBev, Metric::k3d}) {
      const Curve& k = curve(r, 0, m, d, 0);
      EXPECT_EQ(k.thresholds.size(), 40u);
      EXPECT_EQ(k.fp.back(), 1);
      EXPECT_EQ(k.fn.back(), 1);
      EXPECT_NEAR(k.ap_r40, 100.0 * 39.0 / 41.0, 1e-9);
      EXPECT_NEAR(k.ap_r11, 100.0 * 10.0 / 11.0 * 40.0 / 41.0, 1e-9);
      EXPECT_DOUBLE_EQ(curve(r, 0, m, d, 1).ap_r40, 100.0);
    }
    EXPECT_DOUBLE_EQ(curve(r, 0, Metric::kImage, d, 0).ap_r40, 100.0);
    EXPECT_DOUBLE_EQ(curve(r, 0, Metric::kImage, d, 0).ap_r11, 100.0);
  }
}

TEST(EvalAp, OneBoxRotatedByNinetyDegrees) {
  // The best-scoring detection turned by 90 degrees (yaw and alpha): BEV/3D IoU 1/3 fails both
  // sets, as in the shifted case. In 2D it is still found and its orientation similarity is
  // (1 + cos 90)/2 = 1/2: with all 41 found, AOS at threshold i is (i + 1/2)/(i + 1), interpolated
  // to 40.5/41 at every position, so AOS R11 = R40 = 40.5/41.
  auto frames = one_car_per_frame(41);
  frames[0].detections[0].rotation_y += kPi / 2;
  frames[0].detections[0].alpha += kPi / 2;
  const Result r = evaluate(frames, {"Car"});
  for (int d = 0; d < kNumDifficulties; ++d) {
    for (size_t set = 0; set < 2; ++set)
      for (const Metric m : {Metric::kBev, Metric::k3d}) {
        EXPECT_NEAR(curve(r, 0, m, d, set).ap_r40, 100.0 * 39.0 / 41.0, 1e-9);
        EXPECT_NEAR(curve(r, 0, m, d, set).ap_r11, 100.0 * 10.0 / 11.0 * 40.0 / 41.0, 1e-9);
      }
    const Curve& image = curve(r, 0, Metric::kImage, d);
    EXPECT_DOUBLE_EQ(image.ap_r40, 100.0);
    // alpha is stored in single precision; the similarity moves by < 1e-7.
    EXPECT_NEAR(image.aos_r40, 100.0 * 40.5 / 41.0, 1e-5);
    EXPECT_NEAR(image.aos_r11, 100.0 * 40.5 / 41.0, 1e-5);
  }
}

// Counts for one class at the lowest threshold (every detection counted): all scores are equal
// in these scenes, so every threshold counts the same.
struct Counts {
  int valid, tp, fp, fn;
  bool operator==(const Counts&) const = default;
};
std::ostream& operator<<(std::ostream& out, const Counts& c) {
  return out << "{valid " << c.valid << ", tp " << c.tp << ", fp " << c.fp << ", fn " << c.fn
             << "}";
}
Counts counts(const Result& r, Metric m, int difficulty, size_t cls = 0) {
  const Curve& k = curve(r, cls, m, difficulty);
  if (k.thresholds.empty()) return {k.num_ground_truth, 0, -1, -1};
  return {k.num_ground_truth, k.tp.back(), k.fp.back(), k.fn.back()};
}

// One frame: an easy Car found (so that there is a threshold), plus `extra` ground truth and
// detections (score 0.5 like the anchor's).
Frame scene(const std::vector<Spec>& extra_gt, const std::vector<Spec>& extra_det) {
  Frame f;
  f.id = "000000";
  f.ground_truth.push_back(object(placed(0)));
  f.detections.push_back(detection(object(placed(0)), 0.5));
  for (const auto& s : extra_gt) f.ground_truth.push_back(object(s));
  for (const auto& s : extra_det) f.detections.push_back(detection(object(s), 0.5));
  return f;
}

TEST(EvalRules, OcclusionLimits) {
  Spec occluded = placed(1);
  occluded.occluded = 1;
  // Found: ignored in easy (its detection absorbed, no false positive), counted from moderate.
  Result r = evaluate({scene({occluded}, {occluded})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{1, 1, 0, 0}));
  EXPECT_EQ(counts(r, Metric::kImage, 1), (Counts{2, 2, 0, 0}));
  // Missed: no miss in easy, a miss from moderate.
  r = evaluate({scene({occluded}, {})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::k3d, 0), (Counts{1, 1, 0, 0}));
  EXPECT_EQ(counts(r, Metric::k3d, 1), (Counts{2, 1, 0, 1}));
  EXPECT_EQ(counts(r, Metric::k3d, 2), (Counts{2, 1, 0, 1}));
  occluded.occluded = 2;
  r = evaluate({scene({occluded}, {})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kBev, 1), (Counts{1, 1, 0, 0}));
  EXPECT_EQ(counts(r, Metric::kBev, 2), (Counts{2, 1, 0, 1}));
}

TEST(EvalRules, TruncationLimitsAreInclusive) {
  const auto valid = [](double truncation) {
    Spec s = placed(1);
    s.truncated = truncation;
    const Result r = evaluate({scene({s}, {})}, {"Car"});
    return std::array<int, 3>{counts(r, Metric::kImage, 0).valid,
                              counts(r, Metric::kImage, 1).valid,
                              counts(r, Metric::kImage, 2).valid};
  };
  EXPECT_EQ(valid(0.15), (std::array<int, 3>{2, 2, 2}));  // not over 0.15
  EXPECT_EQ(valid(0.16), (std::array<int, 3>{1, 2, 2}));
  EXPECT_EQ(valid(0.30), (std::array<int, 3>{1, 2, 2}));
  EXPECT_EQ(valid(0.31), (std::array<int, 3>{1, 1, 2}));
  EXPECT_EQ(valid(0.50), (std::array<int, 3>{1, 1, 2}));
  EXPECT_EQ(valid(0.51), (std::array<int, 3>{1, 1, 1}));
}

TEST(EvalRules, GroundTruthHeightLimitIgnoresAtTheLimit) {
  const auto valid = [](double height) {
    Spec s = placed(1);
    s.bbox[3] = s.bbox[1] + height;
    const Result r = evaluate({scene({s}, {})}, {"Car"});
    return std::array<int, 3>{counts(r, Metric::kImage, 0).valid,
                              counts(r, Metric::kImage, 1).valid,
                              counts(r, Metric::kImage, 2).valid};
  };
  EXPECT_EQ(valid(40.0), (std::array<int, 3>{1, 2, 2}));  // 40 px is not enough for easy
  EXPECT_EQ(valid(40.01), (std::array<int, 3>{2, 2, 2}));
  EXPECT_EQ(valid(25.0), (std::array<int, 3>{1, 1, 1}));
  EXPECT_EQ(valid(25.01), (std::array<int, 3>{1, 2, 2}));
}

TEST(EvalRules, SmallDetectionsAreIgnored) {
  // An unmatched 39 px detection: no false positive in easy, one from moderate on.
  Spec small = placed(1);
  small.bbox[3] = small.bbox[1] + 39;
  Result r = evaluate({scene({}, {small})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{1, 1, 0, 0}));
  EXPECT_EQ(counts(r, Metric::kImage, 1), (Counts{1, 1, 1, 0}));
  // A 40 px one is not small for easy (detections: strictly under the limit).
  small.bbox[3] = small.bbox[1] + 40;
  r = evaluate({scene({}, {small})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{1, 1, 1, 0}));
  // A valid easy Car (41 px) matched only by a 39.5 px detection (IoU 39.5/41): in easy the
  // ignored detection takes the match, so the Car is neither found nor missed.
  Spec car = placed(1);
  car.bbox[3] = car.bbox[1] + 41;
  Spec det = car;
  det.bbox[3] = det.bbox[1] + 39.5;
  r = evaluate({scene({car}, {det})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{2, 1, 0, 0}));
  EXPECT_EQ(counts(r, Metric::kImage, 1), (Counts{2, 2, 0, 0}));
}

TEST(EvalRules, NeighbouringClassesAreIgnoredNotMissed) {
  // A Van is neither a miss for Car nor, when detected as a Car, a false positive.
  const Spec van = placed(1, "Van");
  Spec van_as_car = van;
  van_as_car.type = "Car";
  Result r = evaluate({scene({van}, {van_as_car})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{1, 1, 0, 0}));
  EXPECT_EQ(counts(r, Metric::k3d, 2), (Counts{1, 1, 0, 0}));
  r = evaluate({scene({van}, {})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 1), (Counts{1, 1, 0, 0}));
  // A Truck is no neighbour: a Car detection on it is a false positive.
  const Spec truck = placed(1, "Truck");
  Spec truck_as_car = truck;
  truck_as_car.type = "Car";
  r = evaluate({scene({truck}, {truck_as_car})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{1, 1, 1, 0}));
  // Person_sitting for Pedestrian (class index 0 here).
  Spec sitting = placed(2, "Person_sitting");
  Spec sitting_as_pedestrian = sitting;
  sitting_as_pedestrian.type = "Pedestrian";
  Frame f =
      scene({sitting, placed(3, "Pedestrian")}, {sitting_as_pedestrian, placed(3, "Pedestrian")});
  r = evaluate({f}, {"Pedestrian", "Cyclist"});
  EXPECT_EQ(counts(r, Metric::kBev, 0), (Counts{1, 1, 0, 0}));
  // Cyclist has no neighbour: the Person_sitting is neither counted nor absorbs anything.
  EXPECT_EQ(counts(r, Metric::kBev, 0, 1).valid, 0);
  // Detections of other classes are no false positives: the Pedestrians for Car.
  r = evaluate({f}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{1, 1, 0, 0}));
}

TEST(EvalRules, DontCareRegionsAbsorbImageFalsePositives) {
  // A Car detection lying inside a DontCare region: no 2D false positive, but BEV and 3D have no
  // such regions, so there it counts.
  Spec region = placed(1, "DontCare");
  region.bbox = {200, 80, 400, 200};
  region.dimensions = {-1, -1, -1};
  region.location = {-1000, -1000, -1000};
  Spec inside = placed(2);
  inside.bbox = {250, 100, 350, 150};
  Result r = evaluate({scene({region}, {inside})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{1, 1, 0, 0}));
  EXPECT_EQ(counts(r, Metric::kBev, 0), (Counts{1, 1, 1, 0}));
  EXPECT_EQ(counts(r, Metric::k3d, 0), (Counts{1, 1, 1, 0}));
  // Exactly 70 % of the detection inside the region is not more than the Car's 0.7.
  Spec partly = inside;
  partly.bbox = {330, 100, 430, 150};  // 70 of 100 px wide inside
  r = evaluate({scene({region}, {partly})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{1, 1, 1, 0}));
  partly.bbox = {329, 100, 429, 150};  // 71 of 100 inside
  r = evaluate({scene({region}, {partly})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{1, 1, 0, 0}));
}

TEST(EvalRules, MatchingNeedsStrictlyMoreThanTheThreshold) {
  // 2D: a detection covering exactly 70 % of a Car's box (IoU 0.7) is no match: a false positive
  // and a miss; 71 % is a match.
  Spec car = placed(1);
  car.bbox = {200, 100, 300, 200};
  Spec det = car;
  det.bbox = {200, 100, 270, 200};
  Result r = evaluate({scene({car}, {det})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{2, 1, 1, 1}));
  det.bbox = {200, 100, 271, 200};
  r = evaluate({scene({car}, {det})}, {"Car"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{2, 2, 0, 0}));
  // BEV: a 2 x 2 footprint inside a 4 x 2 Pedestrian footprint, IoU exactly 0.5, fails the
  // official 0.5 and passes the loose 0.25.
  Spec ped = placed(1, "Pedestrian");
  ped.dimensions = {1.7, 2, 4};
  Spec small = ped;
  small.dimensions = {1.7, 2, 2};
  small.location[0] += 1;
  Frame f;
  f.ground_truth = {object(placed(0, "Pedestrian")), object(ped)};
  f.detections = {detection(object(placed(0, "Pedestrian")), 0.5), detection(object(small), 0.5)};
  r = evaluate({f}, {"Pedestrian"});
  EXPECT_EQ(counts(r, Metric::kBev, 0), (Counts{2, 1, 1, 1}));
  const Curve& loose = curve(r, 0, Metric::kBev, 0, 1);
  EXPECT_EQ(loose.tp.back(), 2);
  EXPECT_EQ(loose.fp.back(), 0);
}

// Regression (issue 14): scores were parsed as floats, so 0.50000002 and 0.50000001 became one
// value (0.5f). One Car, two detections on it read from text: B (listed first, IoU 0.98) and A
// (exact, a hair higher). With doubles the devkit's threshold pass gives the Car to A, the only
// threshold is A's score and B, below it, drops out: one TP, no FP. With the tie B takes the
// Car in that pass (first of equal scores), the threshold is 0.5, and in the counting pass A
// matches (higher overlap) and B, not below the threshold, is a false positive.
TEST(EvalRules, ScoresKeepDoublePrecision) {
  ASSERT_EQ(static_cast<float>(0.50000002), static_cast<float>(0.50000001));  // the premise
  const kitti::Object gt = object(placed(0));
  Spec near = placed(0);
  near.bbox[0] += 2;
  const auto parsed = [](const Spec& s, const std::string& score) {
    std::string line = kitti::format_line(detection(object(s), 0.0));
    line = line.substr(0, line.rfind(' ') + 1) + score;  // the score's text as written
    return kitti::parse_line(line, "det.txt:1");
  };
  const auto evaluate_scores = [&](const std::string& a, const std::string& b) {
    Frame f;
    f.id = "000000";
    f.ground_truth = {gt};
    f.detections = {parsed(near, b), parsed(placed(0), a)};
    return evaluate({f}, {"Car"});
  };
  const Result doubles = evaluate_scores("0.50000002", "0.50000001");
  EXPECT_EQ(counts(doubles, Metric::kImage, 0), (Counts{1, 1, 0, 0}));
  EXPECT_EQ(curve(doubles, 0, Metric::kImage, 0).thresholds, (std::vector<double>{0.50000002}));
  EXPECT_NEAR(curve(doubles, 0, Metric::kImage, 0).ap_r11, 100.0 / 11, 1e-9);  // one GT: 1/11
  const Result tied = evaluate_scores("0.5", "0.5");  // what float parsing made of them
  EXPECT_EQ(counts(tied, Metric::kImage, 0), (Counts{1, 1, 1, 0}));
  EXPECT_NEAR(curve(tied, 0, Metric::kImage, 0).ap_r11, 50.0 / 11, 1e-9);
}

TEST(EvalRules, AosNeedsEveryOrientation) {
  auto frames = one_car_per_frame(3);
  EXPECT_TRUE(evaluate(frames, {"Car"}).aos);
  frames[2].detections[0].alpha = -10.0;
  const Result r = evaluate(frames, {"Car"});
  EXPECT_FALSE(r.aos);
  EXPECT_TRUE(r.classes[0].sets[0].curves[0][0].orientation.empty());
}

TEST(EvalRules, ClassNamesAreCaseInsensitive) {
  auto frames = one_car_per_frame(2);
  frames[0].ground_truth[0].type = "car";
  frames[1].detections[0].type = "CAR";
  const Result r = evaluate(frames, {"cAr"});
  EXPECT_EQ(counts(r, Metric::kImage, 0), (Counts{2, 2, 0, 0}));
  EXPECT_THROW(class_spec("Tram"), std::runtime_error);
}

TEST(EvalLoad, FilesListsAndErrors) {
  const auto dir = std::filesystem::temp_directory_path() / "cn3d_eval_load_test";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir / "labels");
  std::filesystem::create_directories(dir / "dets");
  const std::string car =
      "Car 0.00 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62";
  std::ofstream(dir / "labels" / "000007.txt") << car << "\n";
  std::ofstream(dir / "labels" / "000008.txt") << car << "\n";
  std::ofstream(dir / "dets" / "000007.txt") << car << " 0.9\n\n";
  EXPECT_EQ(frames_in(dir / "labels"), (std::vector<std::string>{"000007", "000008"}));
  EXPECT_EQ(parse_frame_list("7,000008"), (std::vector<std::string>{"000007", "000008"}));
  std::ofstream(dir / "val.txt") << "000008\n7\n";
  EXPECT_EQ(parse_frame_list((dir / "val.txt").string()),
            (std::vector<std::string>{"000008", "000007"}));

  size_t missing = 0;
  const auto frames = load_frames(dir / "labels", dir / "dets", {"000007", "000008"}, &missing);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].detections.size(), 1u);
  EXPECT_TRUE(frames[1].detections.empty());  // no file: no detections
  EXPECT_EQ(missing, 1u);

  std::ofstream(dir / "dets" / "000008.txt") << car << " 0.9\n" << car << "\n";  // no score
  try {
    load_frames(dir / "labels", dir / "dets", {"000008"});
    ADD_FAILURE() << "a detection line without a score was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("000008.txt:2:"), std::string::npos) << e.what();
  }
  std::ofstream(dir / "dets" / "000008.txt") << car << " 0.9\nCar 0 0 x\n";
  try {
    load_frames(dir / "labels", dir / "dets", {"000008"});
    ADD_FAILURE() << "a malformed line was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("000008.txt:2:"), std::string::npos) << e.what();
  }
  EXPECT_THROW(load_frames(dir / "labels", dir / "dets", {"000009"}), std::runtime_error);
  std::filesystem::remove_all(dir);
}

TEST(EvalReport, JsonHoldsEveryNumberAndTheTableTheUsualRows) {
  auto frames = one_car_per_frame(41);
  frames[17].detections.clear();
  const Result r = evaluate(frames, {"Car", "Pedestrian"});
  const auto j = to_json(r);
  EXPECT_EQ(j["frames"], 41);
  EXPECT_EQ(j["classes"]["Car"]["num_ground_truth"], (std::vector<int>{41, 41, 41}));
  EXPECT_EQ(j["classes"]["Car"]["official"]["min_overlap"]["3d"], 0.7);
  EXPECT_EQ(j["classes"]["Car"]["loose"]["min_overlap"]["bev"], 0.5);
  EXPECT_EQ(j["classes"]["Pedestrian"]["loose"]["min_overlap"]["3d"], 0.25);
  EXPECT_DOUBLE_EQ(j["classes"]["Car"]["official"]["3d"]["ap_r40"][1].get<double>(), 97.5);
  EXPECT_EQ(j["classes"]["Car"]["official"]["bev"]["curves"]["hard"]["precision"].size(), 41u);
  EXPECT_EQ(j["classes"]["Car"]["official"]["3d"]["ap_r40_ceiling"].size(), 3u);
  EXPECT_EQ(j["classes"]["Car"]["official"]["3d"]["ap_r40_by_recall"].size(), 3u);
  EXPECT_EQ(j["classes"]["Car"]["official"]["aos"]["curves"]["easy"]["orientation"].size(), 41u);
  EXPECT_EQ(j["classes"]["Car"]["official"]["bbox"]["curves"]["easy"]["tp"].size(), 40u);
  const std::string table = format_table(r);
  EXPECT_NE(table.find("Car AP@0.70, 0.70, 0.70:\nbbox AP:90.9091, 90.9091, 90.9091\n"),
            std::string::npos)
      << table;
  EXPECT_NE(table.find("Car AP_R40@0.70, 0.50, 0.50:\nbbox AP:97.5000, 97.5000, 97.5000\n"),
            std::string::npos)
      << table;
  EXPECT_NE(table.find("aos  AP:"), std::string::npos);
}

// Real frames 000000-000005 (named: the shared folder holds more, and the counts below are of
// these six), their labels as both ground truth and detections (score 1). With fewer valid
// objects n than 41 the devkit's recall grid is only partly filled: n thresholds at precision 1,
// so AP|R11 = ceil(n/4)/11 and AP|R40 = (n - 1)/40. Counted by hand from the files:
// Car: 000003 (103 px) easy; 000002 (33 px) and 000004's first (30 px) from moderate; the
// 000001 (22 px) and the second 000004 (21 px) Cars are under 25 px. Pedestrian: 000000 and
// 000005, both easy. Cyclist: the only one (000001) has occlusion 3, never evaluated.
TEST(EvalKitti, RealLabelsAsBothInputs) {
  CN3D_REQUIRE_KITTI();
  std::vector<Frame> frames;
  for (const std::string id : {"000000", "000001", "000002", "000003", "000004", "000005"}) {
    Frame f;
    f.id = id;
    f.ground_truth = kitti::read_file(test::kitti_dir() / "label_2" / (id + ".txt"));
    for (auto o : f.ground_truth) f.detections.push_back(detection(o, 1.0));
    frames.push_back(std::move(f));
  }
  const Result r = evaluate(frames, {"Car", "Pedestrian", "Cyclist"});
  EXPECT_FALSE(r.aos);  // the DontCare rows, taken as detections, have alpha -10
  const int valid[3][3] = {{1, 3, 3}, {2, 2, 2}, {0, 0, 0}};
  for (size_t c = 0; c < 3; ++c)
    for (size_t set = 0; set < 2; ++set)
      for (int m = 0; m < kNumMetrics; ++m)
        for (int d = 0; d < kNumDifficulties; ++d) {
          const Curve& k = curve(r, c, static_cast<Metric>(m), d, set);
          const int n = valid[c][d];
          SCOPED_TRACE(r.classes[c].spec.name + " " + metric_name(static_cast<Metric>(m)) + " " +
                       difficulty_name(d));
          EXPECT_EQ(k.num_ground_truth, n);
          ASSERT_EQ(k.thresholds.size(), static_cast<size_t>(n));
          if (n > 0) {
            EXPECT_EQ(k.tp.back(), n);
            EXPECT_EQ(k.fp.back(), 0);
            EXPECT_EQ(k.fn.back(), 0);
          }
          EXPECT_DOUBLE_EQ(k.ap_r11, n > 0 ? 100.0 * ((n + 3) / 4) / 11.0 : 0.0);
          EXPECT_DOUBLE_EQ(k.ap_r40, n > 0 ? 100.0 * (n - 1) / 40.0 : 0.0);
        }
  // Without the DontCare rows among the detections, AOS is evaluated and equals the 2D AP.
  for (auto& f : frames)
    std::erase_if(f.detections, [](const kitti::Object& o) { return o.type == "DontCare"; });
  const Result with_aos = evaluate(frames, {"Car", "Pedestrian"});
  ASSERT_TRUE(with_aos.aos);
  for (size_t c = 0; c < 2; ++c)
    for (int d = 0; d < kNumDifficulties; ++d) {
      const Curve& k = curve(with_aos, c, Metric::kImage, d);
      EXPECT_NEAR(k.aos_r11, k.ap_r11, 1e-9);
      EXPECT_NEAR(k.aos_r40, k.ap_r40, 1e-9);
    }
}

}  // namespace
}  // namespace cn3d::eval
