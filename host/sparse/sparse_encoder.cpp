#include "host/sparse/sparse_encoder.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <random>
#include <stdexcept>

#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {
namespace {

SparseLayerSpec subm(const std::string& block, int index, int channels_in, int channels_out,
                     const std::string& key) {
  SparseLayerSpec s;
  s.name = "middle_encoder." + block + "." + std::to_string(index);
  s.bn_prefix = "middle_encoder." + block + "." + std::to_string(index + 1);
  s.submanifold = true;
  s.in_channels = channels_in;
  s.out_channels = channels_out;
  s.rulebook = key;
  return s;
}

SparseLayerSpec down(const std::string& block, int channels_in, int channels_out,
                     const std::string& key, std::array<int, 3> kernel = {3, 3, 3},
                     std::array<int, 3> stride = {2, 2, 2},
                     std::array<int, 3> padding = {1, 1, 1}) {
  SparseLayerSpec s = subm(block, 0, channels_in, channels_out, key);
  s.submanifold = false;
  s.kernel = kernel;
  s.stride = stride;
  s.padding = padding;
  return s;
}

constexpr size_t kBevLocal = 16;

// CPU time of the calling thread: the rulebook cost without the wait for a loaded machine.
double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

}  // namespace

std::vector<SparseLayerSpec> kitti_sparse_encoder_layers() {
  return {
      subm("conv0", 0, 4, 16, "subm0"),
      subm("conv0", 3, 16, 16, "subm0"),
      down("down0", 16, 32, "down0"),
      subm("conv1", 0, 32, 32, "subm1"),
      subm("conv1", 3, 32, 32, "subm1"),
      down("down1", 32, 64, "down1"),
      subm("conv2", 0, 64, 64, "subm2"),
      subm("conv2", 3, 64, 64, "subm2"),
      subm("conv2", 6, 64, 64, "subm2"),
      down("down2", 64, 64, "down2"),
      subm("conv3", 0, 64, 64, "subm3"),
      subm("conv3", 3, 64, 64, "subm3"),
      subm("conv3", 6, 64, 64, "subm3"),
      down("down3", 64, 64, "down3", {3, 1, 1}, {2, 1, 1}, {0, 0, 0}),
  };
}

std::vector<SparseLayerWeights> random_sparse_encoder_weights(
    const std::vector<SparseLayerSpec>& layers, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::vector<SparseLayerWeights> weights;
  for (const auto& spec : layers) {
    SparseLayerWeights w;
    const int volume = spec.geometry().volume();
    const float scale =
        std::sqrt(3.0f / static_cast<float>(std::min(volume, 9) * spec.in_channels));
    w.weight.resize(static_cast<size_t>(volume) * static_cast<size_t>(spec.in_channels) *
                    static_cast<size_t>(spec.out_channels));
    for (auto& v : w.weight) v = u(rng) * scale;
    for (int c = 0; c < spec.out_channels; ++c) {
      w.bn.weight.push_back(1.0f + 0.2f * u(rng));
      w.bn.bias.push_back(0.1f * u(rng));
      w.bn.running_mean.push_back(0.1f * u(rng));
      w.bn.running_var.push_back(1.0f + 0.5f * u(rng));
    }
    weights.push_back(std::move(w));
  }
  return weights;
}

SparseEncoder::SparseEncoder(rt::Context& context, const VoxelGridConfig& config,
                             std::vector<SparseLayerSpec> layers,
                             const std::vector<SparseLayerWeights>& weights, rt::BufferArena& arena,
                             SparseEncoderLimits limits)
    : context_(context), arena_(arena), config_(config), layers_(std::move(layers)) {
  config_.validate();
  if (layers_.empty()) throw std::invalid_argument("SparseEncoder: no layers");
  if (weights.size() != layers_.size())
    throw std::invalid_argument("SparseEncoder: " + std::to_string(weights.size()) +
                                " weight sets for " + std::to_string(layers_.size()) + " layers");
  const int max_sites = limits.max_sites > 0 ? limits.max_sites : 4 * config_.max_voxels;
  const GridShape shape = grid_shape(config_);
  Stage first;
  first.grid = sparse::SparseGrid{1, static_cast<int>(shape.depth), static_cast<int>(shape.height),
                                  static_cast<int>(shape.width)};
  first.capacity = config_.max_voxels;
  stages_.push_back(std::move(first));

  std::map<std::string, size_t> key_index;
  int channels = config_.num_point_features;
  int in_stride = config_.num_point_features;
  size_t feature_floats = 0;
  for (size_t l = 0; l < layers_.size(); ++l) {
    const SparseLayerSpec& spec = layers_[l];
    if (spec.in_channels != channels)
      throw std::invalid_argument("SparseEncoder: layer " + spec.name + " takes " +
                                  std::to_string(spec.in_channels) + " channels, its input has " +
                                  std::to_string(channels));
    const int stage_in = static_cast<int>(stages_.size()) - 1;
    LayerPlan plan;
    plan.stage_in = stage_in;
    const auto found = key_index.find(spec.rulebook);
    if (found != key_index.end()) {
      const RulebookPlan& rb = rulebooks_[found->second];
      if (!spec.submanifold || !rb.submanifold || rb.stage_in != stage_in ||
          rb.geometry.kernel != spec.kernel)
        throw std::invalid_argument("SparseEncoder: layer " + spec.name + " reuses rulebook " +
                                    spec.rulebook + " of a different stage or geometry");
      plan.rulebook = found->second;
    } else {
      RulebookPlan rb;
      rb.key = spec.rulebook;
      rb.submanifold = spec.submanifold;
      rb.geometry = spec.geometry();
      rb.stage_in = stage_in;
      if (spec.submanifold) {
        rb.stage_out = stage_in;
      } else {
        const Stage& prev = stages_.back();
        Stage next;
        next.grid = rb.geometry.output_grid(prev.grid);
        const int64_t bound =
            std::min<int64_t>(int64_t{prev.capacity} * rb.geometry.max_fanout(), next.grid.cells());
        next.capacity = static_cast<int>(std::min<int64_t>(bound, max_sites));
        stages_.push_back(std::move(next));
        rb.stage_out = static_cast<int>(stages_.size()) - 1;
      }
      rb.table = arena.plan<int32_t>(
          "sparse_rulebook_" + rb.key,
          static_cast<size_t>(stages_[static_cast<size_t>(rb.stage_out)].capacity) *
              static_cast<size_t>(rb.geometry.volume()));
      key_index[rb.key] = rulebooks_.size();
      plan.rulebook = rulebooks_.size();
      rulebooks_.push_back(std::move(rb));
    }
    plan.stage_out = rulebooks_[plan.rulebook].stage_out;
    plan.output_buffer = static_cast<int>(l % 2);
    const SparseConvShape conv_shape{spec.in_channels, in_stride, spec.out_channels,
                                     spec.geometry().volume(), spec.leaky_slope};
    convs_.push_back(std::make_unique<SparseConv>(context, conv_shape, weights[l].weight,
                                                  weights[l].bn, spec.name));
    channels = spec.out_channels;
    in_stride = convs_.back()->out_stride();
    feature_floats = std::max(
        feature_floats, static_cast<size_t>(stages_[static_cast<size_t>(plan.stage_out)].capacity) *
                            static_cast<size_t>(in_stride));
    plans_.push_back(plan);
  }
  features_[0] = arena.plan<float>("sparse_features_a", feature_floats);
  features_[1] = arena.plan<float>("sparse_features_b", feature_floats);

  const Stage& last = stages_.back();
  if (last.grid.batch != 1) throw std::invalid_argument("SparseEncoder: batch 1 only");
  bev_shape_ = FeatureMapShape{channels * last.grid.depth, last.grid.height, last.grid.width};
  bev_index_ = arena.plan<int32_t>("sparse_bev_index", static_cast<size_t>(last.grid.cells()));
  bev_ = arena.plan_output<float>("sparse_bev", bev_shape_.padded_size());
  bev_index_host_.assign(static_cast<size_t>(last.grid.cells()), -1);
  bev_kernel_ = context.kernel("sparse_to_bev.cl", "sparse_to_bev",
                               rt::BuildOptions()
                                   .define("DEPTH", last.grid.depth)
                                   .define("CHANNELS", channels)
                                   .define("IN_STRIDE", in_stride));
}

const sparse::Rulebook& SparseEncoder::rulebook(const std::string& key) const {
  for (const auto& rb : rulebooks_)
    if (rb.key == key) return rb.rulebook;
  throw std::out_of_range("SparseEncoder: no rulebook " + key);
}

double SparseEncoder::rulebook_ms(const std::string& key, bool cpu) const {
  for (const auto& rb : rulebooks_)
    if (rb.key == key) return cpu ? rb.build_cpu_ms : rb.build_ms;
  throw std::out_of_range("SparseEncoder: no rulebook " + key);
}

std::vector<std::string> SparseEncoder::rulebook_keys() const {
  std::vector<std::string> keys;
  for (const auto& rb : rulebooks_) keys.push_back(rb.key);
  return keys;
}

void SparseEncoder::build_rulebooks(const VoxelSet& voxels) {
  const int n0 = voxels.num_voxels;
  if (n0 < 0 || n0 > config_.max_voxels || voxels.coords.size() < static_cast<size_t>(n0) * 4)
    throw std::invalid_argument("SparseEncoder: voxel set does not match the config");
  Stage& first = stages_.front();
  first.sites.grid = first.grid;
  first.sites.coords.assign(voxels.coords.begin(), voxels.coords.begin() + n0 * 4);
  // Host: every rulebook of the frame, checked against the planned capacities before any
  // device write.
  using clock = std::chrono::steady_clock;
  for (RulebookPlan& rb : rulebooks_) {
    const auto start = clock::now();
    const double cpu_start = thread_cpu_ms();
    Stage& in = stages_[static_cast<size_t>(rb.stage_in)];
    // The voxels come in voxel order: the first rulebook sorts them (and carries the time).
    if (&rb == &rulebooks_.front()) builder_.sort(in.sites, in.sorted);
    if (rb.submanifold) {
      builder_.submanifold(in.sites, in.sorted, rb.geometry, rb.rulebook);
    } else {
      Stage& out = stages_[static_cast<size_t>(rb.stage_out)];
      builder_.strided(in.sites, rb.geometry, rb.rulebook, out.sites);
      out.sorted.keys.resize(static_cast<size_t>(out.sites.size()));
      for (int i = 0; i < out.sites.size(); ++i) {
        const int32_t* c = &out.sites.coords[static_cast<size_t>(i) * 4];
        out.sorted.keys[static_cast<size_t>(i)] = out.grid.key(c[0], c[1], c[2], c[3]);
      }
      out.sorted.index.clear();  // strided outputs come sorted by key
      if (out.sites.size() > out.capacity)
        throw std::runtime_error(
            "SparseEncoder: rulebook " + rb.key + " gives " + std::to_string(out.sites.size()) +
            " active sites, over the planned capacity of " + std::to_string(out.capacity) +
            " for stage " + std::to_string(rb.stage_out) +
            " (raise SparseEncoderLimits::max_sites)");
    }
    rb.build_ms = std::chrono::duration<double, std::milli>(clock::now() - start).count();
    rb.build_cpu_ms = thread_cpu_ms() - cpu_start;
  }
}

void SparseEncoder::run(const VoxelSet& voxels, const rt::Buffer<float>& voxel_features,
                        const LayerObserver& observer) {
  const int n0 = voxels.num_voxels;
  if (n0 < 0 || n0 > config_.max_voxels || voxels.coords.size() < static_cast<size_t>(n0) * 4)
    throw std::invalid_argument("SparseEncoder::run: voxel set does not match the config");
  if (voxel_features.size() < static_cast<size_t>(n0) * config_.num_point_features)
    throw std::invalid_argument("SparseEncoder::run: voxel feature buffer too small");
  build_rulebooks(voxels);
  for (RulebookPlan& rb : rulebooks_)
    arena_.get(rb.table).write(context_.queue(), rb.rulebook.neighbors);

  // Device: the layers, ping-ponging between two feature buffers.
  rt::Buffer<float> input = voxel_features;
  int num_in = n0;
  for (size_t l = 0; l < layers_.size(); ++l) {
    const LayerPlan& plan = plans_[l];
    const RulebookPlan& rb = rulebooks_[plan.rulebook];
    const rt::Buffer<float> output = arena_.get(features_[static_cast<size_t>(plan.output_buffer)]);
    convs_[l]->run(input, num_in, arena_.get(rb.table), rb.rulebook.num_out, output);
    if (observer) observer(l, output, rb.rulebook.num_out);
    input = output;
    num_in = rb.rulebook.num_out;
  }

  // Densify: the site row of every cell of the last stage, then one pass over the map.
  const Stage& last = stages_.back();
  std::fill(bev_index_host_.begin(), bev_index_host_.end(), -1);
  for (int i = 0; i < last.sites.size(); ++i) {
    const int32_t* c = &last.sites.coords[static_cast<size_t>(i) * 4];
    bev_index_host_[static_cast<size_t>(last.grid.key(c[0], c[1], c[2], c[3]))] = i;
  }
  auto index = arena_.get(bev_index_);
  index.write(context_.queue(), bev_index_host_);
  auto bev = arena_.get(bev_);
  rt::check(bev_kernel_.setArg(0, input.cl()), "clSetKernelArg(features)");
  rt::check(bev_kernel_.setArg(1, index.cl()), "clSetKernelArg(index)");
  rt::check(bev_kernel_.setArg(2, static_cast<cl_int>(bev_shape_.height)), "clSetKernelArg(h)");
  rt::check(bev_kernel_.setArg(3, static_cast<cl_int>(bev_shape_.width)), "clSetKernelArg(w)");
  rt::check(bev_kernel_.setArg(4, bev.cl()), "clSetKernelArg(bev)");
  context_.enqueue(bev_kernel_, "sparse_to_bev",
                   cl::NDRange(round_up(static_cast<size_t>(bev_shape_.width), kBevLocal),
                               static_cast<size_t>(bev_shape_.height)),
                   cl::NDRange(kBevLocal, 1));
}

}  // namespace cn3d
