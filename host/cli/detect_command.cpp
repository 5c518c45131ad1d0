// centernet3d detect: run the detector over one frame or a folder of frames.
#include <charconv>
#include <cmath>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>

#include "host/cli/commands.h"
#include "host/cli/progress.h"
#include "host/cli/startup_report.h"
#include "host/io/frame_list.h"
#include "host/kitti/calib.h"
#include "host/kitti/export.h"
#include "host/kitti/label.h"
#include "host/model/safetensors.h"
#include "host/network/detector.h"
#include "host/synth/scene.h"
#include "host/synth/scene_labels.h"
#include "host/viz/bev_image.h"

namespace cn3d::cli {
namespace {

namespace fs = std::filesystem;

// One frame's inputs: the points and, where asked for, its calibration and ground truth.
struct Frame {
  std::string name;
  PointCloud cloud;
  std::optional<kitti::Calib> calib;
  std::optional<kitti::ImageSize> image_size;  // for --format kitti
  std::vector<Box> ground_truth;  // the built-in scene's objects or --labels, for --bev
};

// "W,H" or the path of an image_sizes.txt file ("frame W H" lines).
class ImageSizes {
 public:
  explicit ImageSizes(const std::optional<std::string>& option) {
    if (!option) return;
    int w = 0, h = 0;
    char comma = 0;
    std::istringstream in(*option);
    if (in >> w >> comma >> h && comma == ',' && in.peek() == EOF) {
      if (w < 1 || h < 1 || w > 100000 || h > 100000)
        throw UsageError("--image-size must be positive W,H, got '" + *option + "'");
      fixed_ = kitti::ImageSize{w, h};
    } else {
      per_frame_ = kitti::read_image_sizes(*option);
      if (per_frame_.empty()) throw UsageError("--image-size file " + *option + " lists no frames");
    }
  }
  bool given() const { return fixed_.has_value() || !per_frame_.empty(); }
  kitti::ImageSize of(const std::string& frame) const {
    if (fixed_) return *fixed_;
    const auto it = per_frame_.find(frame);
    if (it == per_frame_.end())
      throw std::runtime_error("no image size for frame " + frame + " in the --image-size file");
    return it->second;
  }

 private:
  std::optional<kitti::ImageSize> fixed_;
  std::map<std::string, kitti::ImageSize> per_frame_;
};

// A file used for every frame, or a folder holding <frame><extension> per frame.
fs::path per_frame_path(const fs::path& option, const std::string& frame, const char* extension) {
  return fs::is_directory(option) ? option / (frame + extension) : option;
}

// Reads everything one frame needs before it reaches the device, so a bad file in a folder is
// reported and skipped without touching the detector.
Frame load_frame(const Args& args, const ModelConfig& config, const ImageSizes& image_sizes,
                 const std::vector<fs::path>& files, size_t index) {
  Frame frame;
  if (files.empty()) {
    SceneOptions scene_options;
    scene_options.seed = static_cast<uint64_t>(args.get_int("seed", 0, 0, INT64_MAX));
    scene_options.num_features = config.voxel.num_point_features;  // 5: a single sweep
    SyntheticScene scene = make_synthetic_scene(scene_options);
    frame.name = "synthetic_" + std::to_string(scene_options.seed);
    frame.cloud = std::move(scene.points);
    for (const auto& object : scene.objects) frame.ground_truth.push_back(to_box(object));
  } else {
    frame.name = files[index].stem().string();
    frame.cloud = read_point_file(files[index], config.voxel.num_point_features);
  }
  // Labels are only drawn, so they are read only with --bev; only KITTI output and drawn labels
  // use the calibration: a frame without one is not lost to a --calib that nothing reads.
  const auto labels = args.has("bev") ? args.get("labels") : std::nullopt;
  const bool calib_used = args.get_or("format", "json") == "kitti" || labels;
  if (const auto calib = args.get("calib"); calib && calib_used)
    frame.calib = kitti::read_calib(per_frame_path(*calib, frame.name, ".txt"));
  if (image_sizes.given()) frame.image_size = image_sizes.of(frame.name);
  if (labels) {
    if (!frame.calib) throw UsageError("--labels needs --calib (labels are in the camera frame)");
    for (const auto& object : kitti::read_file(per_frame_path(*labels, frame.name, ".txt")))
      if (object.type != "DontCare")
        frame.ground_truth.push_back(kitti::from_kitti_object(object, *frame.calib));
  }
  return frame;
}

nlohmann::ordered_json frame_json(const std::string& frame, const Detection& detection,
                                  const ModelConfig& config) {
  nlohmann::ordered_json boxes = nlohmann::ordered_json::array();
  for (const Box& box : detection.boxes) {
    nlohmann::ordered_json b = {{"class", config.classes.at(static_cast<size_t>(box.cls))},
                                {"score", box.score},
                                {"x", box.x},
                                {"y", box.y},
                                {"z", box.z},
                                {"l", box.l},
                                {"w", box.w},
                                {"h", box.h},
                                {"yaw", box.yaw}};
    if (box.has_velocity) {
      b["vx"] = box.velocity[0];
      b["vy"] = box.velocity[1];
    }
    boxes.push_back(std::move(b));
  }
  nlohmann::ordered_json timing = nlohmann::ordered_json::object();
  for (const auto& stage : detection.timing) timing[stage.stage] = stage.ms;
  timing["total"] = detection.total_ms();
  return {{"frame", frame}, {"boxes", std::move(boxes)}, {"timing_ms", std::move(timing)}};
}

void write_dump(const fs::path& path, const std::string& frame, const ModelConfig& config,
                const std::vector<DumpTensor>& dump) {
  std::vector<TensorToWrite> tensors;
  for (const auto& tensor : dump)
    tensors.push_back(f32_tensor(tensor.name, tensor.shape, tensor.values));
  write_safetensors(path, tensors, {{"frame", frame}, {"model", config.name}});
}

void write_bev(const fs::path& path, const Frame& frame, const Detection& detection,
               const ModelConfig& config) {
  BevImageOptions options;
  const auto& range = config.voxel.point_range;
  options.area = {range[0], range[1], range[3], range[4]};
  BevImage image(options);
  image.draw_points(frame.cloud);
  for (const Box& box : frame.ground_truth)
    image.draw_box({box.x, box.y, box.l, box.w, box.yaw}, kGroundTruthColour, false);
  for (const Box& box : detection.boxes)
    image.draw_box({box.x, box.y, box.l, box.w, box.yaw}, kPredictionColour, true);
  image.write_png(path);
}

}  // namespace

int run_detect(const Args& args) {
  const fs::path model_path = args.required("model");
  const std::string format = args.get_or("format", "json");
  if (format != "json" && format != "kitti")
    throw UsageError("--format must be json or kitti, got '" + format + "'");
  const ImageSizes image_sizes(args.get("image-size"));
  const auto calib_option = args.get("calib");
  if (format == "kitti" && (!calib_option || !image_sizes.given()))
    throw UsageError(
        "--format kitti needs --calib and --image-size (the 2D box is clipped to the image)");
  const auto output_dir = args.get("output");

  DetectorOptions options;
  options.device = args.get_or("device", "");
  options.enable_dump = args.has("dump");
  if (const auto t = args.get("threshold")) {
    float value = 0.0f;
    const auto [end, error] = std::from_chars(t->data(), t->data() + t->size(), value);
    if (error != std::errc() || end != t->data() + t->size() || !std::isfinite(value) ||
        value < 0.0f)
      throw UsageError("--threshold must be a finite number >= 0, got '" + *t + "'");
    options.score_threshold = value;
  }
  if (args.has("top-k")) options.top_k = static_cast<int>(args.get_int("top-k", 50, 1, 100000));
  options.program_cache_dir = program_cache_option(args);
  options.memory = memory_plan_option(args);
  const bool verbose = args.has("verbose");

  // Inputs first, so a bad path fails before the (slower) model preparation.
  std::vector<fs::path> files;
  bool folder = false;  // a folder of frames: --bev names a folder too
  if (const auto points = args.get("points")) {
    files = list_point_files(*points);
    folder = fs::is_directory(*points);
  }
  if (args.has("dump") && folder) throw UsageError("--dump takes a single frame");
  // KITTI lines carry no frame name: a folder's frames on stdout could not be told apart.
  if (format == "kitti" && folder && !output_dir)
    throw UsageError("--format kitti on a folder needs --output (one result file per frame)");
  if (output_dir) fs::create_directories(*output_dir);

  Detector detector(model_path, options);
  const ModelConfig& config = detector.config();
  std::cerr << "model: " << model_path.string() << " (" << config.name << ", "
            << config.classes.size() << " classes)\ndevice: " << detector.device().summary()
            << "\n";
  if (verbose) {
    print_device_memory(std::cerr, detector);
    print_memory_plan(std::cerr, detector);
  }

  const size_t frame_count = files.empty() ? 1 : files.size();
  Progress progress("detect", frame_count);
  std::map<std::string, double> stage_totals;
  size_t total_boxes = 0;
  double total_ms = 0.0;
  size_t failed_frames = 0;
  // One frame of a folder that cannot be read or detected (say, more sparse sites than
  // planned) must not cost the others: report it, go on, and exit non-zero at the end. A
  // device error that leaves the Detector unusable still ends the run.
  const auto skip_frame = [&](size_t i, const std::exception& error) {
    ++failed_frames;
    std::cerr << "error: frame " << files[i].stem().string() << ": " << error.what()
              << " (skipped)\n";
    progress.update(i + 1, files[i].stem().string());
  };
  for (size_t i = 0; i < frame_count; ++i) {
    Frame frame;
    try {
      frame = load_frame(args, config, image_sizes, files, i);
    } catch (const UsageError&) {
      throw;
    } catch (const std::exception& error) {
      if (!folder) throw;
      skip_frame(i, error);
      continue;
    }
    if (frame.cloud.non_finite_dropped > 0)
      std::cerr << "warning: " << frame.name << ": " << frame.cloud.non_finite_dropped
                << " points with NaN/Inf values dropped\n";

    std::vector<DumpTensor> dump;
    Detection detection;
    try {
      detection = detector.detect(frame.cloud, args.has("dump") ? &dump : nullptr);
    } catch (const std::exception& error) {
      if (!folder || !detector.usable()) throw;
      skip_frame(i, error);
      continue;
    }
    if (detection.voxelization.dropped_at_voxel_cap > 0)
      std::cerr << "warning: " << frame.name << ": voxel cap of " << config.voxel.max_voxels
                << " reached; " << detection.voxelization.dropped_at_voxel_cap
                << " points dropped\n";
    if (verbose && i == 0)
      print_startup(std::cerr, detector, detection.total_ms(), ms_since_process_start());
    total_boxes += detection.boxes.size();
    total_ms += detection.total_ms();
    for (const auto& stage : detection.timing) stage_totals[stage.stage] += stage.ms;

    if (format == "json") {
      const auto json = frame_json(frame.name, detection, config);
      if (output_dir) {
        std::ofstream out(fs::path(*output_dir) / (frame.name + ".json"));
        out << json.dump(2) << "\n";
        if (!out)
          throw std::runtime_error("cannot write " + *output_dir + "/" + frame.name + ".json");
      } else {
        std::cout << (folder ? json.dump() : json.dump(2)) << "\n";  // JSON Lines for folders
      }
    } else {
      const auto objects =
          kitti::export_boxes(detection.boxes, *frame.calib, *frame.image_size, config.classes);
      if (output_dir) {
        kitti::write_file(fs::path(*output_dir) / (frame.name + ".txt"), objects);
      } else {
        for (const auto& object : objects) std::cout << kitti::format_line(object) << "\n";
      }
    }

    if (const auto bev = args.get("bev")) {
      const fs::path bev_path = folder ? fs::path(*bev) / (frame.name + ".png") : fs::path(*bev);
      if (folder) fs::create_directories(*bev);
      write_bev(bev_path, frame, detection, config);
    }
    if (const auto dump_path = args.get("dump")) write_dump(*dump_path, frame.name, config, dump);
    progress.update(i + 1, frame.name);
  }
  progress.finish();

  const size_t done = frame_count - failed_frames;
  const double per_frame = static_cast<double>(std::max<size_t>(done, 1));
  std::cerr << "frames: " << done << ", boxes: " << total_boxes << ", mean " << total_ms / per_frame
            << " ms per frame (" << 1000.0 * static_cast<double>(done) / std::max(total_ms, 1e-9)
            << " fps)";
  std::cerr << "; per stage:";
  for (const char* stage : Network::kStages)
    std::cerr << " " << stage << " " << stage_totals[stage] / per_frame;
  std::cerr << " ms\n";
  if (failed_frames > 0) {
    std::cerr << "error: " << failed_frames << " of " << frame_count
              << " frames could not be read or detected (listed above)\n";
    return 1;
  }
  return 0;
}

}  // namespace cn3d::cli
