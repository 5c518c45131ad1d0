#include "host/network/network.h"

#include <chrono>
#include <stdexcept>

#include "host/decode/decode_params.h"
#include "host/ops/feature_map.h"
#include "host/sparse/sparse_encoder_model.h"

namespace cn3d {
namespace {

using Clock = std::chrono::steady_clock;

std::vector<float> tensor_copy(const Model& model, const std::string& name) {
  const auto values = model.tensor(name);
  return {values.begin(), values.end()};
}

Conv2dParams conv2d_params(const Model& model, const Conv2dLayer& layer) {
  Conv2dParams params;
  params.in_channels = layer.in_channels;
  params.out_channels = layer.out_channels;
  params.kernel_size = layer.kernel;
  params.weight = tensor_copy(model, layer.prefix + ".weight");
  if (layer.bias) params.bias = tensor_copy(model, layer.prefix + ".bias");
  if (!layer.bn_prefix.empty()) params.batch_norm = model.batch_norm(layer.bn_prefix);
  params.leaky_relu = layer.leaky_relu;
  return params;
}

std::vector<HeadModuleParams> head_params(const Model& model, const Topology& topology) {
  std::vector<HeadModuleParams> modules;
  for (const auto& module : topology.head) {
    HeadModuleParams params =
        head_module_params(module, topology.head_in_channels, topology.head_channels);
    const std::string prefix = "bbox_head." + module.name;
    params.hidden_weight = tensor_copy(model, prefix + ".0.weight");
    params.hidden_bias = tensor_copy(model, prefix + ".0.bias");
    params.out_weight = tensor_copy(model, prefix + ".2.weight");
    params.out_bias = tensor_copy(model, prefix + ".2.bias");
    modules.push_back(std::move(params));
  }
  return modules;
}

// The arena's steps: the index of each stage in Network::kStages.
enum Step : int { kVoxelFeatures = 1, kEncoder = 2, kBackbone = 3, kHead = 4, kDecode = 5 };

// For the op constructors of the Ops initializer list: the buffers they plan belong to `step`.
rt::BufferArena& at_step(rt::BufferArena& arena, Step step) {
  arena.begin_step(step);
  return arena;
}

// "center_pred" -> "center": the --dump names of issue 6.
std::string dump_name(const std::string& module) {
  const std::string suffix = "_pred";
  return module.ends_with(suffix) ? module.substr(0, module.size() - suffix.size()) : module;
}

}  // namespace

struct Network::Ops {
  Ops(rt::Context& context, const Model& model, const Topology& topology, rt::BufferArena& arena,
      bool plan_dump, const MemoryPlan& memory)
      : voxelizer(model.config().voxel),
        voxel_features(context, model.config().voxel, at_step(arena, kVoxelFeatures)),
        encoder(context, model.config().voxel, sparse_encoder_layers(model),
                sparse_encoder_weights(model), at_step(arena, kEncoder)),
        offset_conv(context, conv2d_params(model, topology.offset_mask_conv)),
        dcn(context,
            DeformConv2dParams{topology.dcn.in_channels, topology.dcn.out_channels,
                               tensor_copy(model, topology.dcn.prefix + ".weight"),
                               tensor_copy(model, topology.dcn.prefix + ".bias"),
                               model.batch_norm(topology.dcn.bn_prefix), true},
            static_cast<int>(topology.bev_height), static_cast<int>(topology.bev_width)),
        deconv(context,
               ConvTranspose2dParams{topology.deconv.in_channels,
                                     topology.deconv.out_channels,
                                     tensor_copy(model, topology.deconv.prefix + ".weight"),
                                     {},
                                     model.batch_norm(topology.deconv.bn_prefix),
                                     true}),
        head(context, head_params(model, topology), static_cast<int>(topology.head_height),
             static_cast<int>(topology.head_width), at_step(arena, kHead), std::nullopt,
             memory.head_strip_rows, memory.fuse_head_epilogue),
        decode(decode_params(model.config())),
        peaks(context, decode, model.config().num_classes(), static_cast<int>(topology.head_height),
              static_cast<int>(topology.head_width), at_step(arena, kDecode), plan_dump) {
    arena.begin_step(kBackbone);
    const int rows = static_cast<int>(topology.bev_height),
              cols = static_cast<int>(topology.bev_width);
    blocks.reserve(topology.backbone_blocks.size());
    for (const auto& layer : topology.backbone_blocks) {
      blocks.emplace_back(context, conv2d_params(model, layer));
      blocks.back().reserve(rows, cols);  // Winograd scratch now, not on the first frame
    }
    offset_conv.reserve(rows, cols);
    bev_shape = {topology.backbone_blocks.back().out_channels, rows, cols};
    map_a = arena.plan<float>("backbone_a", bev_shape.padded_size());
    map_b = arena.plan<float>("backbone_b", bev_shape.padded_size());
    offsets = arena.plan<float>(
        "dcn_offset_mask",
        FeatureMapShape{topology.offset_mask_conv.out_channels, rows, cols}.padded_size());
    upsampled_shape = deconv.output_shape(rows, cols);
    upsampled = arena.plan_output<float>("head_input", upsampled_shape.padded_size());
  }

  Voxelizer voxelizer;
  VoxelFeatureEncoder voxel_features;
  SparseEncoder encoder;
  std::vector<Conv2d> blocks;
  Conv2d offset_conv;
  DeformConv2d dcn;
  ConvTranspose2d deconv;
  Head head;
  DecodeParams decode;
  KSWarpPeaks peaks;
  FeatureMapShape bev_shape;
  FeatureMapShape upsampled_shape;
  rt::BufferId<float> map_a, map_b, offsets, upsampled;
};

Network::Network(rt::Context& context, const Model& model, bool plan_dump, const MemoryPlan& memory)
    : context_(context),
      config_(model.config()),
      topology_(model.topology()),
      plan_dump_(plan_dump) {
  arena_.set_sharing(memory.share);
  if (plan_dump) arena_.keep_outputs_until(kDecode);  // run() reads them for the dump at the end
  ops_ = std::make_unique<Ops>(context, model, topology_, arena_, plan_dump, memory);
  const auto start = Clock::now();
  arena_.allocate(context);
  allocate_ms_ = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

DeviceMemory Network::device_memory() const {
  return {.total = context_.live_bytes(),
          .activations = arena_.allocated_bytes(),
          .activations_unshared = arena_.planned_bytes(),
          .scratch = context_.scratch_bytes()};
}

Network::~Network() = default;

void Network::set_score_threshold(float threshold) {
  ops_->peaks.set_threshold(threshold);
  ops_->decode.score_threshold = threshold;
  config_.decode.score_threshold = threshold;
}

void Network::set_top_k(int top_k) {
  ops_->peaks.set_top_k(top_k);
  ops_->decode.top_k = top_k;
  config_.decode.top_k = top_k;
}

double Detection::total_ms() const {
  double total = 0.0;
  for (const auto& stage : timing) total += stage.ms;
  return total;
}

Detection Network::run(PointCloudView cloud, std::vector<DumpTensor>* dump) {
  if (dump && !plan_dump_) throw std::logic_error("Network::run: dump requested but not planned");
  Ops& ops = *ops_;
  Detection out;
  auto stage_start = Clock::now();
  const auto end_stage = [&](const char* name) {
    context_.finish();
    const auto now = Clock::now();
    out.timing.push_back(
        {name, std::chrono::duration<double, std::milli>(now - stage_start).count()});
    stage_start = now;
  };
  auto& queue = context_.queue();

  ops.voxelizer.voxelize(cloud, voxels_);
  out.voxelization = voxels_.stats;
  out.num_voxels = voxels_.num_voxels;
  end_stage("voxelize");

  ops.voxel_features.run(voxels_);
  end_stage("voxel_features");

  ops.encoder.run(voxels_, ops.voxel_features.features());
  end_stage("sparse_encoder");

  // Backbone: four 3x3 convs ping-ponging between two maps, the offset conv, DCNv2, the
  // transposed conv to the head resolution.
  auto a = arena_.get(ops.map_a), b = arena_.get(ops.map_b);
  auto offsets = arena_.get(ops.offsets), upsampled = arena_.get(ops.upsampled);
  const int rows = ops.bev_shape.height, cols = ops.bev_shape.width;
  const rt::Buffer<float> bev = ops.encoder.bev();
  const rt::Buffer<float>* input = &bev;
  for (size_t i = 0; i < ops.blocks.size(); ++i) {
    rt::Buffer<float>& output = i % 2 == 0 ? a : b;
    ops.blocks[i].run(*input, rows, cols, output);
    input = &output;
  }
  rt::Buffer<float>& blocks_out = ops.blocks.size() % 2 == 1 ? a : b;
  rt::Buffer<float>& dcn_out = ops.blocks.size() % 2 == 1 ? b : a;
  ops.offset_conv.run(blocks_out, rows, cols, offsets);
  ops.dcn.run(blocks_out, offsets, dcn_out);
  ops.deconv.run(dcn_out, rows, cols, upsampled);
  end_stage("backbone");

  ops.head.run(upsampled);
  end_stage("head");

  const auto& head = ops.head;
  const int head_rows = head.height(), head_cols = head.width(), classes = config_.num_classes();
  const HeadOutputs outputs = head_outputs(head, config_.decode.box_convention);
  const auto candidates = ops.peaks.run(outputs, dump != nullptr);
  out.candidates = ops.peaks.last_candidate_count();
  out.boxes = decode_boxes(candidates, ops.decode);
  if (config_.network.velocity) {
    // Split heads regress velocity in their own module; Merge heads in channels 8, 9 of reg.
    const bool split = config_.network.head == HeadVariant::kSplit;
    const auto velocity = head.output(head.module_index(split ? "vel_pred" : "reg_pred"));
    const size_t first = split ? 0 : 8;
    const size_t plane = static_cast<size_t>(head_rows) * static_cast<size_t>(head_cols);
    for (size_t i = 0; i < candidates.size(); ++i) {
      const size_t pixel = static_cast<size_t>(candidates[i].row) * head_cols + candidates[i].col;
      float v[2];
      velocity.read(queue, std::span<float>(v, 1), first * plane + pixel);
      velocity.read(queue, std::span<float>(v + 1, 1), (first + 1) * plane + pixel);
      out.boxes[i].has_velocity = true;
      out.boxes[i].velocity = {v[0], v[1]};
    }
  }
  end_stage("decode");

  if (dump) {
    const int features = config_.voxel.num_point_features;
    const size_t n = static_cast<size_t>(voxels_.num_voxels);
    dump->push_back({"voxel_features",
                     {static_cast<int64_t>(n), features},
                     ops.voxel_features.features().read(queue, n * features)});
    const auto coords = ops.voxel_features.coords().read(queue, n * 4);
    dump->push_back({"voxel_coords",
                     {static_cast<int64_t>(n), 4},
                     std::vector<float>(coords.begin(), coords.end())});
    const auto planar = [&](const char* name, const rt::Buffer<float>& buffer,
                            const FeatureMapShape& shape) {
      dump->push_back({name,
                       {shape.channels, shape.height, shape.width},
                       blocked_to_planar(buffer.read(queue), shape)});
    };
    planar("bev", ops.encoder.bev(), ops.encoder.bev_shape());
    planar("backbone", upsampled, ops.upsampled_shape);
    for (int m = 0; m < head.module_count(); ++m)
      dump->push_back({dump_name(head.module_name(m)),
                       {head.out_channels(m), head_rows, head_cols},
                       head.output(m).read(queue)});
    dump->push_back(
        {"confidence", {classes, head_rows, head_cols}, ops.peaks.confidence().read(queue)});
  }
  return out;
}

}  // namespace cn3d
