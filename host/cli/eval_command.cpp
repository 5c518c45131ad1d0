#include <chrono>
#include <fstream>
#include <iostream>
#include <sstream>

#include "host/cli/commands.h"
#include "host/eval/kitti_eval.h"
#include "host/eval/report.h"

namespace cn3d::cli {
namespace {

std::vector<std::string> split_classes(const std::string& text) {
  std::vector<std::string> names;
  std::stringstream in(text);
  for (std::string name; std::getline(in, name, ',');)
    if (!name.empty()) names.push_back(name);
  if (names.empty()) throw UsageError("--classes names no class");
  return names;
}

}  // namespace

int run_eval(const Args& args) {
  const std::string labels = args.required("labels");
  const std::string detections = args.required("detections");
  const auto classes = split_classes(args.get_or("classes", "Car,Pedestrian,Cyclist"));
  for (const auto& name : classes) eval::class_spec(name);  // unknown names fail before loading

  const auto ids =
      args.has("frames") ? eval::parse_frame_list(*args.get("frames")) : eval::frames_in(labels);
  if (ids.empty()) throw std::runtime_error("no label files in " + labels);
  size_t missing = 0;
  const auto t0 = std::chrono::steady_clock::now();
  const auto frames = eval::load_frames(labels, detections, ids, &missing);
  const auto t1 = std::chrono::steady_clock::now();
  const eval::Result result = eval::evaluate(frames, classes);
  const auto t2 = std::chrono::steady_clock::now();

  std::cout << "frames: " << result.num_frames << " (" << missing
            << " without a detection file, counted as no detections)\n"
            << "ground-truth objects: " << result.num_ground_truth_objects
            << ", detections: " << result.num_detections << "\n";
  if (!result.aos) std::cout << "AOS not evaluated: a detection has alpha = -10\n";
  std::cout << "\n" << eval::format_table(result);
  const auto ms = [](auto a, auto b) {
    return std::chrono::duration<double, std::milli>(b - a).count();
  };
  std::cout << "\ntime: load " << ms(t0, t1) << " ms, evaluate " << ms(t1, t2) << " ms\n";

  if (const auto output = args.get("output")) {
    std::ofstream out(*output, std::ios::trunc);
    if (!out) throw std::runtime_error("cannot write " + *output);
    out << eval::to_json(result).dump(2) << "\n";
    if (!out) throw std::runtime_error("write failed for " + *output);
    std::cout << "wrote " << *output << "\n";
  }
  return 0;
}

}  // namespace cn3d::cli
