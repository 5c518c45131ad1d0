// KITTI object evaluation with the semantics of the official devkit's evaluate_object (and of the
// common Python port that prints AP|R11 and AP|R40 at two sets of overlap thresholds).
//
// Per class and difficulty the ground truth is cleaned (ignored, neighbouring class, DontCare),
// detections are matched greedily per ground-truth box with an overlap strictly greater than the
// class threshold, score thresholds are chosen at up to 41 recall steps, precision (and the
// orientation similarity for AOS) is interpolated as max over higher recalls, and AP is the mean of
// the interpolated precision at recall positions 0, 0.1, .., 1 (R11) or 1/40, 2/40, .., 1 (R40).
// docs/evaluation.md describes every rule and the differences to the two reference tools.
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "host/kitti/label.h"

namespace cn3d::eval {

inline constexpr int kNumSamplePoints = 41;
inline constexpr int kNumDifficulties = 3;  // easy, moderate, hard
inline constexpr int kNumMetrics = 3;       // image 2D box, bird's-eye view, 3D box

enum class Metric { kImage = 0, kBev = 1, k3d = 2 };

// The evaluation limits of one difficulty level.
struct DifficultyLimits {
  double min_height;      // ground truth of this 2D box height or less is ignored (pixels);
                          // detections strictly lower are ignored
  int max_occlusion;      // ground truth more occluded is ignored
  double max_truncation;  // ground truth more truncated is ignored
};
const std::array<DifficultyLimits, kNumDifficulties>& difficulty_limits();
const char* difficulty_name(int difficulty);  // "easy", "moderate", "hard"
const char* metric_name(Metric metric);       // "bbox", "bev", "3d"

// Minimum overlap per metric (image, bev, 3d).
using Overlaps = std::array<double, kNumMetrics>;

// An evaluated class: its name as written in label files and its two threshold sets, the
// official one (Car 0.7, others 0.5 everywhere) and the looser one the Python port also prints.
struct ClassSpec {
  std::string name;
  std::string neighbour;  // ground truth of this class is ignored, not missed ("" if none)
  std::array<Overlaps, 2> min_overlaps;
};

// Car, Pedestrian, Cyclist, Van, Person_sitting, Truck (case-insensitive); throws otherwise.
ClassSpec class_spec(std::string_view name);

struct Frame {
  std::string id;
  std::vector<kitti::Object> ground_truth;
  std::vector<kitti::Object> detections;  // every one has a score
};

// One precision/recall curve: a class, difficulty, metric and threshold set.
struct Curve {
  int num_ground_truth = 0;         // valid ground truth (the recall denominator)
  std::vector<double> thresholds;   // score thresholds, at most 41, descending
  std::vector<int> tp, fp, fn;      // counts at each threshold
  std::vector<double> similarity;   // summed orientation similarity at each threshold (AOS)
  std::vector<double> precision;    // 41 values, interpolated (max over higher recalls)
  std::vector<double> orientation;  // 41 values of AOS, interpolated; empty without AOS
  double ap_r11 = 0.0, ap_r40 = 0.0;
  double aos_r11 = 0.0, aos_r40 = 0.0;  // only with AOS
  // Not the devkit's, for small sets (docs/evaluation.md): the devkit's AP|R40 of a perfect
  // detector with this many valid objects ((n - 1) / 40 below 41 of them: 30 for 13), and AP|R40
  // with precision taken at the true recall positions k/40, which a perfect detector scores 100.
  double ap_r40_ceiling = 0.0;
  double ap_r40_by_recall = 0.0;
};

struct ThresholdSetResult {
  Overlaps min_overlap{};
  // [metric][difficulty]; AOS lives in the image metric's curves.
  std::array<std::array<Curve, kNumDifficulties>, kNumMetrics> curves;
};

struct ClassResult {
  ClassSpec spec;
  std::array<ThresholdSetResult, 2> sets;  // official, loose
};

struct Result {
  size_t num_frames = 0;
  size_t num_ground_truth_objects = 0;
  size_t num_detections = 0;
  // AOS is evaluated unless a detection has alpha == -10 (the devkit's "no orientation").
  bool aos = true;
  std::vector<ClassResult> classes;
};

Result evaluate(const std::vector<Frame>& frames, const std::vector<std::string>& classes);

// Building blocks, exposed for the tests.

// The devkit's score thresholds: the scores of the true positives (sorted descending) that come
// closest to the recall steps 0, 1/40, .., 1 given `num_ground_truth` valid objects.
std::vector<double> score_thresholds(std::vector<double> scores, int num_ground_truth);

// The devkit's AP|R40 of a perfect detector given `num_ground_truth` valid objects, in percent.
double ap_r40_ceiling(int num_ground_truth);

// AP over the interpolated precision at 41 recall positions, in percent.
double average_precision_r11(const std::vector<double>& interpolated);
double average_precision_r40(const std::vector<double>& interpolated);

// Loading.

// Frame ids of the .txt files in `dir`, sorted.
std::vector<std::string> frames_in(const std::filesystem::path& dir);

// A comma-separated list of ids, or the path of a file with one id per line (the ImageSets
// files); ids shorter than six digits are zero-padded ("7" -> "000007").
std::vector<std::string> parse_frame_list(const std::string& list_or_file);

// Ground truth from `labels_dir`/ID.txt (must exist) and detections from `detections_dir`/ID.txt
// (a missing file means no detections; a missing folder is an error). Malformed lines, and
// detection lines without a score, are errors naming the file and line. `missing_detection_files`
// (if given) counts the frames without a detection file.
std::vector<Frame> load_frames(const std::filesystem::path& labels_dir,
                               const std::filesystem::path& detections_dir,
                               const std::vector<std::string>& ids,
                               size_t* missing_detection_files = nullptr);

}  // namespace cn3d::eval
