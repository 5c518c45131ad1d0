#include "host/network/detector.h"

#include <chrono>
#include <future>
#include <stdexcept>
#include <utility>

namespace cn3d {

namespace {

using Clock = std::chrono::steady_clock;

double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

}  // namespace

Detector::Detector(const std::filesystem::path& model_file, const DetectorOptions& options) {
  const auto start = Clock::now();
  // Reading and validating the model file and opening the device are both serial and neither
  // needs the other, so the file is read on a second thread meanwhile (the device's start-up,
  // loading the driver and its compiler, is the longer of the two on PoCL).
  auto read = std::async(std::launch::async, [&model_file, start] {
    Model model = Model::load(model_file);
    return std::pair{std::move(model), ms_since(start)};
  });
  try {
    open_device(options);
  } catch (...) {
    read.get();  // a bad model file is reported first, as when the two ran one after the other
    throw;
  }
  auto [model, read_ms] = read.get();
  startup_.model_read = read_ms;
  build_network(model, options);
  startup_.wall = ms_since(start);
}

Detector::Detector(const Model& model, const DetectorOptions& options) {
  const auto start = Clock::now();
  open_device(options);
  build_network(model, options);
  startup_.wall = ms_since(start);
}

Detector::~Detector() = default;

void Detector::open_device(const DetectorOptions& options) {
  const auto start = Clock::now();
  const auto devices = rt::list_devices();
  context_ = std::make_unique<rt::Context>(
      rt::select_device(devices, rt::device_selector(options.device)),
      rt::Context::Options{.profiling = options.profiling,
                           .extra_build_options = options.extra_build_options});
  context_->use_program_cache(options.program_cache_dir.value_or(rt::ProgramCache::default_dir()));
  startup_.device = ms_since(start);
}

void Detector::build_network(const Model& model, const DetectorOptions& options) {
  const auto start = Clock::now();
  network_ = std::make_unique<Network>(*context_, model, options.enable_dump, options.memory);
  const double network_ms = ms_since(start);
  startup_.program_stats = context_->program_stats();
  startup_.programs = startup_.program_stats.build_ms + startup_.program_stats.load_ms;
  startup_.allocate = network_->allocate_ms();
  startup_.prepare = network_ms - startup_.programs - startup_.allocate;
  if (options.score_threshold) {
    if (!(*options.score_threshold >= 0.0f))
      throw std::invalid_argument("score threshold must be a number >= 0");
    network_->set_score_threshold(*options.score_threshold);
  }
  if (options.top_k) {
    if (*options.top_k < 1) throw std::invalid_argument("top-K must be at least 1");
    network_->set_top_k(*options.top_k);
  }
}

Detection Detector::detect(PointCloudView cloud, std::vector<DumpTensor>* dump) {
  std::lock_guard lock(mutex_);
  if (!failure_.empty())
    throw std::runtime_error("this Detector is unusable (" + failure_ + "); create a new one");
  if (cloud.num_features != config().voxel.num_point_features)
    throw std::invalid_argument(
        "the model expects " + std::to_string(config().voxel.num_point_features) +
        " features per point, the cloud has " + std::to_string(cloud.num_features));
  try {
    return network_->run(cloud, dump);
  } catch (...) {
    // The frame is lost. Wait for whatever it enqueued; if the queue cannot even do that, the
    // device is gone for this Detector.
    try {
      context_->finish();
    } catch (const std::exception& drain) {
      failure_ = std::string("the queue failed after a device error: ") + drain.what();
    }
    throw;
  }
}

bool Detector::usable() const {
  std::lock_guard lock(mutex_);
  return failure_.empty();
}

std::map<std::string, rt::KernelTiming> Detector::kernel_timings() {
  std::lock_guard lock(mutex_);
  return context_->profiler().collect();
}

}  // namespace cn3d
