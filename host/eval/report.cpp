#include "host/eval/report.h"

#include <algorithm>
#include <cstdio>

namespace cn3d::eval {
namespace {

std::string format(const char* pattern, double a, double b, double c) {
  char buffer[128];
  std::snprintf(buffer, sizeof buffer, pattern, a, b, c);
  return buffer;
}

using Curves = std::array<Curve, kNumDifficulties>;

std::string row(const char* label, const Curves& curves, bool r40, bool aos) {
  const auto value = [&](const Curve& c) {
    return aos ? (r40 ? c.aos_r40 : c.aos_r11) : (r40 ? c.ap_r40 : c.ap_r11);
  };
  return std::string(label) + format(aos ? "%.2f, %.2f, %.2f\n" : "%.4f, %.4f, %.4f\n",
                                     value(curves[0]), value(curves[1]), value(curves[2]));
}

nlohmann::json curve_json(const Curve& c, bool aos) {
  nlohmann::json j;
  j["num_ground_truth"] = c.num_ground_truth;
  j["thresholds"] = c.thresholds;
  j["tp"] = c.tp;
  j["fp"] = c.fp;
  j["fn"] = c.fn;
  std::vector<double> recall;
  for (size_t t = 0; t < c.tp.size(); ++t)
    recall.push_back(c.tp[t] + c.fn[t] > 0 ? c.tp[t] / static_cast<double>(c.tp[t] + c.fn[t])
                                           : 0.0);
  j["recall"] = recall;
  if (aos) {
    j["similarity"] = c.similarity;
    j["orientation"] = c.orientation;
  } else {
    j["precision"] = c.precision;
  }
  return j;
}

nlohmann::json metric_json(const Curves& curves, bool aos) {
  nlohmann::json j;
  std::vector<double> r11, r40;
  for (const auto& c : curves) {
    r11.push_back(aos ? c.aos_r11 : c.ap_r11);
    r40.push_back(aos ? c.aos_r40 : c.ap_r40);
  }
  j["ap_r11"] = r11;
  j["ap_r40"] = r40;
  if (!aos) {
    std::vector<double> ceiling, by_recall;
    for (const auto& c : curves) {
      ceiling.push_back(c.ap_r40_ceiling);
      by_recall.push_back(c.ap_r40_by_recall);
    }
    j["ap_r40_ceiling"] = ceiling;
    j["ap_r40_by_recall"] = by_recall;
  }
  nlohmann::json detail = nlohmann::json::object();
  for (int d = 0; d < kNumDifficulties; ++d)
    detail[difficulty_name(d)] = curve_json(curves[static_cast<size_t>(d)], aos);
  j["curves"] = detail;
  return j;
}

}  // namespace

std::string format_table(const Result& result) {
  std::string out;
  for (const auto& cls : result.classes) {
    const auto& counts = cls.sets[0].curves[0];
    out += cls.spec.name + format(" (valid ground truth: easy %.0f, moderate %.0f, hard %.0f)\n",
                                  counts[0].num_ground_truth, counts[1].num_ground_truth,
                                  counts[2].num_ground_truth);
    // The devkit's threshold sampling needs 41 valid objects to reach every recall position.
    if (std::any_of(counts.begin(), counts.end(),
                    [](const Curve& c) { return c.num_ground_truth < kNumSamplePoints; }))
      out += cls.spec.name + ": fewer than 41 valid objects, so AP_R40 cannot exceed " +
             format("%.2f, %.2f, %.2f", counts[0].ap_r40_ceiling, counts[1].ap_r40_ceiling,
                    counts[2].ap_r40_ceiling) +
             " (a perfect detector's); the JSON's ap_r40_by_recall has no such limit\n";
    for (const auto& set : cls.sets) {
      const auto& o = set.min_overlap;
      for (const bool r40 : {false, true}) {
        out += cls.spec.name + (r40 ? " AP_R40@" : " AP@") +
               format("%.2f, %.2f, %.2f:\n", o[0], o[1], o[2]);
        out += row("bbox AP:", set.curves[0], r40, false);
        out += row("bev  AP:", set.curves[1], r40, false);
        out += row("3d   AP:", set.curves[2], r40, false);
        if (result.aos) out += row("aos  AP:", set.curves[0], r40, true);
      }
    }
  }
  return out;
}

nlohmann::json to_json(const Result& result) {
  nlohmann::json j;
  j["frames"] = result.num_frames;
  j["ground_truth_objects"] = result.num_ground_truth_objects;
  j["detections"] = result.num_detections;
  j["aos"] = result.aos;
  j["difficulties"] = {"easy", "moderate", "hard"};
  j["recall_positions"] = kNumSamplePoints;
  nlohmann::json classes = nlohmann::json::object();
  for (const auto& cls : result.classes) {
    nlohmann::json c;
    c["neighbour"] = cls.spec.neighbour;
    std::vector<int> counts;
    for (const auto& curve : cls.sets[0].curves[0]) counts.push_back(curve.num_ground_truth);
    c["num_ground_truth"] = counts;
    const char* set_names[] = {"official", "loose"};
    for (size_t s = 0; s < cls.sets.size(); ++s) {
      const auto& set = cls.sets[s];
      nlohmann::json sj;
      sj["min_overlap"] = {
          {"bbox", set.min_overlap[0]}, {"bev", set.min_overlap[1]}, {"3d", set.min_overlap[2]}};
      for (int m = 0; m < kNumMetrics; ++m)
        sj[metric_name(static_cast<Metric>(m))] =
            metric_json(set.curves[static_cast<size_t>(m)], false);
      if (result.aos) sj["aos"] = metric_json(set.curves[0], true);
      c[set_names[s]] = sj;
    }
    classes[cls.spec.name] = c;
  }
  j["classes"] = classes;
  return j;
}

}  // namespace cn3d::eval
