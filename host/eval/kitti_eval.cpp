#include "host/eval/kitti_eval.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <functional>
#include <iterator>
#include <set>
#include <stdexcept>

#include "host/eval/iou.h"

namespace cn3d::eval {
namespace {

std::string lower(std::string_view text) {
  std::string out(text);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

constexpr int kNoDetection = -1;

// One object as the evaluator sees it.
struct Item {
  std::string type;  // lower case
  ImageBox box;
  Box3d box3d;
  double alpha = 0.0;
  double score = 0.0;
  double truncated = 0.0;
  int occluded = 0;
};

Item make_item(const kitti::Object& o) {
  // Doubles as parsed (kitti::Object), as the devkit and the Python port compute with: thresholds
  // such as `truncated > 0.15` or a 40.00 px height decide as there, and scores that differ
  // beyond float precision keep their order.
  Item item;
  item.type = lower(o.type);
  item.box = {o.bbox[0], o.bbox[1], o.bbox[2], o.bbox[3]};
  item.box3d = {o.location[0],   o.location[1],   o.location[2], o.dimensions[0],
                o.dimensions[1], o.dimensions[2], o.rotation_y};
  item.alpha = o.alpha;
  item.score = o.score.value_or(0.0);
  item.truncated = o.truncated;
  item.occluded = o.occluded;
  return item;
}

// A frame with every overlap it can need computed once: overlap[metric][det * num_gt + gt],
// for every detection against the ground truth of an evaluated class or its neighbour (the
// other pairs are never looked at). Detections of any class take part: one too small for the
// difficulty is an ignored detection that may still absorb a ground-truth match, as in the devkit.
struct PreparedFrame {
  std::vector<Item> gt, det;
  std::vector<int> dontcare;  // ground-truth indices
  std::array<std::vector<double>, kNumMetrics> overlap;
  double at(Metric m, size_t d, size_t g) const {
    return overlap[static_cast<size_t>(m)][d * gt.size() + g];
  }
};

bool footprints_may_meet(const Box3d& a, const Box3d& b) {
  const double reach = 0.5 * (std::hypot(a.l, a.w) + std::hypot(b.l, b.w));
  return std::hypot(a.x - b.x, a.z - b.z) <= reach;
}

PreparedFrame prepare(const Frame& frame, const std::vector<ClassSpec>& specs) {
  PreparedFrame p;
  for (const auto& o : frame.ground_truth) p.gt.push_back(make_item(o));
  for (const auto& o : frame.detections) p.det.push_back(make_item(o));
  for (size_t g = 0; g < p.gt.size(); ++g)
    if (p.gt[g].type == "dontcare") p.dontcare.push_back(static_cast<int>(g));
  std::set<std::string> gt_types;
  for (const auto& spec : specs) {
    gt_types.insert(lower(spec.name));
    if (!spec.neighbour.empty()) gt_types.insert(lower(spec.neighbour));
  }
  for (auto& o : p.overlap) o.assign(p.det.size() * p.gt.size(), 0.0);
  for (size_t d = 0; d < p.det.size(); ++d) {
    for (size_t g = 0; g < p.gt.size(); ++g) {
      if (!gt_types.count(p.gt[g].type)) continue;
      const size_t k = d * p.gt.size() + g;
      const Item& a = p.det[d];
      const Item& b = p.gt[g];
      p.overlap[0][k] = image_iou(a.box, b.box);
      if (footprints_may_meet(a.box3d, b.box3d)) {
        p.overlap[1][k] = bev_iou(a.box3d, b.box3d);
        p.overlap[2][k] = iou_3d(a.box3d, b.box3d);
      }
    }
  }
  return p;
}

// The devkit's cleanData: -1 not of this class (skipped), 0 evaluated, 1 ignored (neighbouring
// class, too occluded / truncated / small ground truth, too small detection).
struct Cleaned {
  std::vector<int> ignored_gt, ignored_det;
  int num_valid = 0;
};

Cleaned clean(const PreparedFrame& p, const ClassSpec& spec, int difficulty) {
  const DifficultyLimits& limits = difficulty_limits()[static_cast<size_t>(difficulty)];
  const std::string name = lower(spec.name);
  const std::string neighbour = lower(spec.neighbour);
  Cleaned c;
  for (const Item& g : p.gt) {
    int valid_class = -1;
    if (g.type == name)
      valid_class = 1;
    else if (!neighbour.empty() && g.type == neighbour)
      valid_class = 0;
    const double height = g.box.bottom - g.box.top;
    const bool ignore = g.occluded > limits.max_occlusion || g.truncated > limits.max_truncation ||
                        height <= limits.min_height;
    if (valid_class == 1 && !ignore) {
      c.ignored_gt.push_back(0);
      ++c.num_valid;
    } else if (valid_class == 0 || (ignore && valid_class == 1)) {
      c.ignored_gt.push_back(1);
    } else {
      c.ignored_gt.push_back(-1);
    }
  }
  for (const Item& d : p.det) {
    const double height = std::fabs(d.box.bottom - d.box.top);
    if (height < limits.min_height)
      c.ignored_det.push_back(1);
    else if (d.type == name)
      c.ignored_det.push_back(0);
    else
      c.ignored_det.push_back(-1);
  }
  return c;
}

struct Stats {
  int tp = 0, fp = 0, fn = 0;
  double similarity = 0.0;     // -1: neither TP nor FP in this frame
  std::vector<double> scores;  // of the true positives
};

// The devkit's computeStatistics for one frame. Without `compute_fp` it only collects the scores
// of the true positives (the best-scoring match of each ground truth); with it, detections below
// `threshold` are dropped and each ground truth takes its best-overlapping detection.
// For each ground-truth box, the detections (in file order) that may match it: not of another
// class, overlap strictly above the threshold. Computed once per curve, used at every threshold.
using Candidates = std::vector<std::vector<int>>;

Candidates candidates(const PreparedFrame& p, const Cleaned& c, Metric metric, double min_overlap) {
  Candidates out(p.gt.size());
  for (size_t g = 0; g < p.gt.size(); ++g) {
    if (c.ignored_gt[g] == -1) continue;
    for (size_t d = 0; d < p.det.size(); ++d)
      if (c.ignored_det[d] != -1 && p.at(metric, d, g) > min_overlap)
        out[g].push_back(static_cast<int>(d));
  }
  return out;
}

Stats statistics(const PreparedFrame& p, const Cleaned& c, const Candidates& matches, Metric metric,
                 double min_overlap, bool compute_fp, bool compute_aos, double threshold) {
  Stats s;
  const size_t nd = p.det.size();
  std::vector<char> assigned(nd, 0), below(nd, 0);
  if (compute_fp)
    for (size_t d = 0; d < nd; ++d) below[d] = p.det[d].score < threshold;
  std::vector<double> delta;
  constexpr double kNone = -10000000.0;
  for (size_t g = 0; g < p.gt.size(); ++g) {
    if (c.ignored_gt[g] == -1) continue;
    int best = kNoDetection;
    double valid = kNone;
    double max_overlap = 0.0;
    bool best_is_ignored = false;
    for (const int candidate : matches[g]) {
      const size_t d = static_cast<size_t>(candidate);
      if (assigned[d] || below[d]) continue;
      const double overlap = p.at(metric, d, g);
      const double score = p.det[d].score;
      if (!compute_fp) {
        if (score > valid) {
          best = static_cast<int>(d);
          valid = score;
        }
      } else if ((overlap > max_overlap || best_is_ignored) && c.ignored_det[d] == 0) {
        max_overlap = overlap;
        best = static_cast<int>(d);
        valid = 1.0;
        best_is_ignored = false;
      } else if (valid == kNone && c.ignored_det[d] == 1) {
        best = static_cast<int>(d);
        valid = 1.0;
        best_is_ignored = true;
      }
    }
    if (valid == kNone) {
      if (c.ignored_gt[g] == 0) ++s.fn;
    } else if (c.ignored_gt[g] == 1 || c.ignored_det[static_cast<size_t>(best)] == 1) {
      assigned[static_cast<size_t>(best)] = 1;
    } else {
      ++s.tp;
      s.scores.push_back(p.det[static_cast<size_t>(best)].score);
      if (compute_aos) delta.push_back(p.gt[g].alpha - p.det[static_cast<size_t>(best)].alpha);
      assigned[static_cast<size_t>(best)] = 1;
    }
  }
  if (!compute_fp) return s;
  for (size_t d = 0; d < nd; ++d)
    if (!assigned[d] && c.ignored_det[d] == 0 && !below[d]) ++s.fp;
  // Unassigned detections lying (mostly) inside a DontCare region are no false positives. The
  // regions have no 3D box, so this only ever applies to the image metric.
  if (metric == Metric::kImage) {
    int absorbed = 0;
    for (int g : p.dontcare)
      for (size_t d = 0; d < nd; ++d) {
        if (assigned[d] || c.ignored_det[d] != 0 || below[d]) continue;
        if (image_overlap_of_first(p.det[d].box, p.gt[static_cast<size_t>(g)].box) > min_overlap) {
          assigned[d] = 1;
          ++absorbed;
        }
      }
    s.fp -= absorbed;
  }
  if (compute_aos) {
    if (s.tp > 0 || s.fp > 0) {
      double sum = 0.0;  // false positives add 0
      for (double angle : delta) sum += (1.0 + std::cos(angle)) / 2.0;
      s.similarity = sum;
    } else {
      s.similarity = -1.0;
    }
  }
  return s;
}

void interpolate(std::vector<double>& values, size_t count) {
  for (size_t i = 0; i < count; ++i)
    values[i] = *std::max_element(values.begin() + static_cast<std::ptrdiff_t>(i), values.end());
}

// The statistics at one score threshold, summed over the frames (similarity only over the
// frames that have a true or false positive, as the devkit sums it).
Stats totals_at(const std::vector<PreparedFrame>& frames, const std::vector<Cleaned>& cleaned,
                const std::vector<Candidates>& matches, Metric metric, double min_overlap,
                bool compute_aos, double threshold) {
  Stats total;
  for (size_t f = 0; f < frames.size(); ++f) {
    const Stats s = statistics(frames[f], cleaned[f], matches[f], metric, min_overlap, true,
                               compute_aos, threshold);
    total.tp += s.tp;
    total.fp += s.fp;
    total.fn += s.fn;
    if (s.similarity != -1.0) total.similarity += s.similarity;
  }
  return total;
}

// AP|R40 at the true recall positions k/40, from the curve at every distinct true-positive
// score: at each position the best precision at that recall or more. The devkit's thresholds
// (one per true positive at most, counted as 1/40 of recall each) only sample these positions
// when there are 40 or more valid objects; this is the same idea without that limit.
double ap_r40_at_recall_positions(const std::vector<Stats>& at_each_score, int num_valid) {
  if (num_valid == 0) return 0.0;
  std::vector<double> best(kNumSamplePoints, 0.0);  // best precision at recall >= k/40
  for (const Stats& s : at_each_score) {
    if (s.tp + s.fp == 0) continue;
    const double precision = s.tp / static_cast<double>(s.tp + s.fp);
    // Recall positions k/40 with k/40 <= tp/num_valid, in integers to avoid rounding at equality.
    const int reached = std::min(kNumSamplePoints - 1, (s.tp * (kNumSamplePoints - 1)) / num_valid);
    for (int k = 1; k <= reached; ++k)
      best[static_cast<size_t>(k)] = std::max(best[static_cast<size_t>(k)], precision);
  }
  return average_precision_r40(best);
}

Curve evaluate_curve(const std::vector<PreparedFrame>& frames, const std::vector<Cleaned>& cleaned,
                     int num_valid, Metric metric, double min_overlap, bool compute_aos) {
  Curve curve;
  curve.num_ground_truth = num_valid;
  std::vector<Candidates> matches;
  matches.reserve(frames.size());
  for (size_t f = 0; f < frames.size(); ++f)
    matches.push_back(candidates(frames[f], cleaned[f], metric, min_overlap));
  std::vector<double> scores;
  for (size_t f = 0; f < frames.size(); ++f) {
    const Stats s =
        statistics(frames[f], cleaned[f], matches[f], metric, min_overlap, false, false, 0.0);
    scores.insert(scores.end(), s.scores.begin(), s.scores.end());
  }
  // The curve at every distinct true-positive score, computed once: the devkit's thresholds are
  // some of these scores, and the AP at the true recall positions reads all of them.
  std::vector<double> distinct = scores;
  std::sort(distinct.begin(), distinct.end(), std::greater<double>());
  distinct.erase(std::unique(distinct.begin(), distinct.end()), distinct.end());
  std::vector<Stats> at_score;
  at_score.reserve(distinct.size());
  for (const double score : distinct)
    at_score.push_back(
        totals_at(frames, cleaned, matches, metric, min_overlap, compute_aos, score));
  curve.ap_r40_by_recall = ap_r40_at_recall_positions(at_score, num_valid);

  curve.thresholds = score_thresholds(std::move(scores), num_valid);
  const size_t n = curve.thresholds.size();
  curve.tp.assign(n, 0);
  curve.fp.assign(n, 0);
  curve.fn.assign(n, 0);
  curve.similarity.assign(n, 0.0);
  for (size_t t = 0; t < n; ++t) {
    const auto it = std::lower_bound(distinct.begin(), distinct.end(), curve.thresholds[t],
                                     std::greater<double>());
    const Stats& s = at_score[static_cast<size_t>(it - distinct.begin())];
    curve.tp[t] = s.tp;
    curve.fp[t] = s.fp;
    curve.fn[t] = s.fn;
    curve.similarity[t] = s.similarity;
  }
  // Never more than 41 thresholds in practice; keep any extra so the interpolation sees them.
  const size_t size = std::max<size_t>(kNumSamplePoints, n);
  curve.precision.assign(size, 0.0);
  if (compute_aos) curve.orientation.assign(size, 0.0);
  for (size_t t = 0; t < n; ++t) {
    const int detections = curve.tp[t] + curve.fp[t];
    if (detections == 0) continue;  // the devkit would divide 0 by 0 here
    curve.precision[t] = curve.tp[t] / static_cast<double>(detections);
    if (compute_aos) curve.orientation[t] = curve.similarity[t] / detections;
  }
  interpolate(curve.precision, n);
  curve.precision.resize(kNumSamplePoints);
  curve.ap_r11 = average_precision_r11(curve.precision);
  curve.ap_r40 = average_precision_r40(curve.precision);
  curve.ap_r40_ceiling = ap_r40_ceiling(num_valid);
  if (compute_aos) {
    interpolate(curve.orientation, n);
    curve.orientation.resize(kNumSamplePoints);
    curve.aos_r11 = average_precision_r11(curve.orientation);
    curve.aos_r40 = average_precision_r40(curve.orientation);
  }
  return curve;
}

}  // namespace

const std::array<DifficultyLimits, kNumDifficulties>& difficulty_limits() {
  static const std::array<DifficultyLimits, kNumDifficulties> limits = {
      DifficultyLimits{40.0, 0, 0.15}, DifficultyLimits{25.0, 1, 0.30},
      DifficultyLimits{25.0, 2, 0.50}};
  return limits;
}

const char* difficulty_name(int difficulty) {
  static const char* names[] = {"easy", "moderate", "hard"};
  return names[difficulty];
}

const char* metric_name(Metric metric) {
  static const char* names[] = {"bbox", "bev", "3d"};
  return names[static_cast<int>(metric)];
}

ClassSpec class_spec(std::string_view name) {
  // Thresholds [official, loose][image, bev, 3d], as the Python port prints them.
  static const std::vector<ClassSpec> specs = {
      {"Car", "Van", {{{0.7, 0.7, 0.7}, {0.7, 0.5, 0.5}}}},
      {"Pedestrian", "Person_sitting", {{{0.5, 0.5, 0.5}, {0.5, 0.25, 0.25}}}},
      {"Cyclist", "", {{{0.5, 0.5, 0.5}, {0.5, 0.25, 0.25}}}},
      {"Van", "", {{{0.7, 0.7, 0.7}, {0.7, 0.5, 0.5}}}},
      {"Person_sitting", "", {{{0.5, 0.5, 0.5}, {0.5, 0.25, 0.25}}}},
      {"Truck", "", {{{0.7, 0.7, 0.7}, {0.5, 0.5, 0.5}}}},
  };
  for (const auto& spec : specs)
    if (lower(spec.name) == lower(name)) return spec;
  throw std::runtime_error("unknown class '" + std::string(name) +
                           "' (known: Car, Pedestrian, Cyclist, Van, Person_sitting, Truck)");
}

std::vector<double> score_thresholds(std::vector<double> scores, int num_ground_truth) {
  std::sort(scores.begin(), scores.end(), std::greater<double>());
  std::vector<double> thresholds;
  double current_recall = 0.0;
  const double n = num_ground_truth;
  for (size_t i = 0; i < scores.size(); ++i) {
    const bool last = i + 1 == scores.size();
    const double left = static_cast<double>(i + 1) / n;
    const double right = last ? left : static_cast<double>(i + 2) / n;
    // Skip this score if the next one lands closer to the current recall step.
    if (!last && right - current_recall < current_recall - left) continue;
    thresholds.push_back(scores[i]);
    current_recall += 1.0 / (kNumSamplePoints - 1.0);
  }
  return thresholds;
}

double ap_r40_ceiling(int num_ground_truth) {
  // A perfect detector: every valid object found, each with its own score, no false positive.
  std::vector<double> scores(static_cast<size_t>(std::max(num_ground_truth, 0)));
  for (size_t i = 0; i < scores.size(); ++i) scores[i] = 1.0 - static_cast<double>(i) * 1e-6;
  const size_t sampled = score_thresholds(std::move(scores), num_ground_truth).size();
  std::vector<double> precision(std::max<size_t>(kNumSamplePoints, sampled), 0.0);
  std::fill_n(precision.begin(), sampled, 1.0);
  return average_precision_r40(precision);
}

double average_precision_r11(const std::vector<double>& interpolated) {
  double sum = 0.0;
  for (size_t i = 0; i < kNumSamplePoints; i += 4) sum += interpolated.at(i);
  return sum / 11.0 * 100.0;
}

double average_precision_r40(const std::vector<double>& interpolated) {
  double sum = 0.0;
  for (size_t i = 1; i < kNumSamplePoints; ++i) sum += interpolated.at(i);
  return sum / 40.0 * 100.0;
}

Result evaluate(const std::vector<Frame>& frames, const std::vector<std::string>& classes) {
  Result result;
  std::vector<ClassSpec> specs;
  for (const auto& name : classes) specs.push_back(class_spec(name));
  result.num_frames = frames.size();
  std::vector<PreparedFrame> prepared;
  prepared.reserve(frames.size());
  for (const auto& frame : frames) {
    for (const auto& d : frame.detections) {
      if (!d.score) throw std::runtime_error("frame " + frame.id + ": a detection has no score");
      if (d.alpha == -10.0) result.aos = false;
    }
    result.num_ground_truth_objects += frame.ground_truth.size();
    result.num_detections += frame.detections.size();
    prepared.push_back(prepare(frame, specs));
  }
  for (const auto& spec : specs) {
    ClassResult class_result;
    class_result.spec = spec;
    for (int difficulty = 0; difficulty < kNumDifficulties; ++difficulty) {
      std::vector<Cleaned> cleaned;
      int num_valid = 0;
      for (const auto& p : prepared) {
        cleaned.push_back(clean(p, spec, difficulty));
        num_valid += cleaned.back().num_valid;
      }
      for (size_t set = 0; set < 2; ++set) {
        auto& set_result = class_result.sets[set];
        set_result.min_overlap = spec.min_overlaps[set];
        for (int m = 0; m < kNumMetrics; ++m) {
          const Metric metric = static_cast<Metric>(m);
          set_result.curves[static_cast<size_t>(m)][static_cast<size_t>(difficulty)] =
              evaluate_curve(prepared, cleaned, num_valid, metric,
                             spec.min_overlaps[set][static_cast<size_t>(m)],
                             metric == Metric::kImage && result.aos);
        }
      }
    }
    result.classes.push_back(std::move(class_result));
  }
  return result;
}

std::vector<std::string> frames_in(const std::filesystem::path& dir) {
  std::error_code error;
  if (!std::filesystem::is_directory(dir, error))
    throw std::runtime_error("label folder " + dir.string() + " does not exist");
  std::vector<std::string> ids;
  for (const auto& entry : std::filesystem::directory_iterator(dir))
    if (entry.is_regular_file() && entry.path().extension() == ".txt")
      ids.push_back(entry.path().stem().string());
  std::sort(ids.begin(), ids.end());
  return ids;
}

std::vector<std::string> parse_frame_list(const std::string& list_or_file) {
  std::string text = list_or_file;
  std::error_code error;
  if (std::filesystem::is_regular_file(list_or_file, error)) {
    std::ifstream in(list_or_file);
    if (!in) throw std::runtime_error("frame list " + list_or_file + ": cannot be opened");
    text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  std::vector<std::string> ids;
  std::string word;
  const auto flush = [&] {
    if (word.empty()) return;
    if (word.size() < 6 && std::all_of(word.begin(), word.end(), [](char ch) {
          return std::isdigit(static_cast<unsigned char>(ch));
        }))
      word.insert(0, 6 - word.size(), '0');
    ids.push_back(word);
    word.clear();
  };
  for (char ch : text) {
    if (ch == ',' || std::isspace(static_cast<unsigned char>(ch)))
      flush();
    else
      word += ch;
  }
  flush();
  if (ids.empty()) throw std::runtime_error("frame list '" + list_or_file + "' names no frame");
  return ids;
}

std::vector<Frame> load_frames(const std::filesystem::path& labels_dir,
                               const std::filesystem::path& detections_dir,
                               const std::vector<std::string>& ids,
                               size_t* missing_detection_files) {
  // A missing frame file means "no detections", but a missing folder is a mistyped path: it
  // would silently score every class 0.
  std::error_code status_error;
  if (!std::filesystem::is_directory(detections_dir, status_error))
    throw std::runtime_error("detection folder " + detections_dir.string() +
                             (std::filesystem::exists(detections_dir, status_error)
                                  ? " is not a folder"
                                  : " does not exist"));
  std::vector<Frame> frames;
  size_t missing = 0;
  for (const auto& id : ids) {
    Frame frame;
    frame.id = id;
    frame.ground_truth = kitti::read_file(labels_dir / (id + ".txt"));
    const auto detection_path = detections_dir / (id + ".txt");
    std::error_code error;
    if (std::filesystem::exists(detection_path, error)) {
      std::ifstream in(detection_path);
      if (!in)
        throw std::runtime_error("detection file " + detection_path.string() +
                                 ": cannot be opened");
      std::string line;
      for (int number = 1; std::getline(in, line); ++number) {
        if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
        const std::string where = detection_path.string() + ":" + std::to_string(number);
        frame.detections.push_back(kitti::parse_line(line, where));
        if (!frame.detections.back().score)
          throw std::runtime_error(where + ": a detection needs 16 columns (the score last)");
      }
    } else {
      ++missing;
    }
    frames.push_back(std::move(frame));
  }
  if (missing_detection_files) *missing_detection_files = missing;
  return frames;
}

}  // namespace cn3d::eval
