// The CenterNet3D head (spec §4): Split (six modules) or Merge (three modules) variant. Each
// module is Conv2d 3x3 pad 1 with bias, LeakyReLU, Conv2d 1x1 with bias, then a per-channel
// activation. All modules read the same input, so their 3x3 convs run as ONE wide conv
// (in -> sum of hidden channels, host/ops/conv2d) into a CHW8 hidden map; then one 1x1 launch per
// module (kernels/head.cl) writes that module's PLANAR [out][H][W] output map.
//
// Row strips: the hidden map (768 channels for a Split head) and the conv's Winograd scratch
// would take ~1 GB at KITTI's 400 x 352, so maps taller than max_strip_rows run in horizontal
// strips: each strip's input rows plus a halo (the row below, and above it one output tile of
// the conv, so the strip's Winograd tiles line up with the whole map's) are copied out, the
// wide conv runs on them, and the 1x1s write the strip's rows of the full output maps. The halo
// rows' hidden values are computed and dropped (2 tile rows per strip: ~3% more 3x3 work at
// KITTI size; measured on PoCL the head takes 7-25% longer, docs/benchmarks.md "Device
// memory"). Results are bit-identical to one whole-map run (tests/head_test.cpp).
//
// Fused epilogue: with a Winograd conv whose output chunks (Conv2d::winograd_chunk_blocks) each
// hold whole modules (hidden channels of 128 or 64, as every shipped config has), the 1x1s run
// inside the conv's output transform (kernels/winograd.cl, winograd_output_head): each tile's
// hidden values go from registers into the module's 1x1, so the hidden map (768 channels for a
// Split head) is never written, read back or even allocated, and by default the head runs
// whole, without strips. The same sums in the same order: bit-identical to the separate 1x1
// pass (tests/head_test.cpp), which stays for the direct conv (GPUs) and other channel counts.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "host/model/model_config.h"
#include "host/ops/conv2d.h"
#include "runtime/arena.h"
#include "runtime/buffer.h"
#include "runtime/context.h"

namespace cn3d {

// HeadVariant (kSplit, kMerge) and the per-channel output Activation are the model config's
// (host/model/model_config.h); kernels/head.cl reads an activation as an int: 0 none,
// 1 sigmoid, 2 tanh, 3 sigmoid − 0.5.
using HeadActivation = Activation;
static_assert(static_cast<int>(Activation::kNone) == 0 &&
              static_cast<int>(Activation::kSigmoid) == 1 &&
              static_cast<int>(Activation::kTanh) == 2 &&
              static_cast<int>(Activation::kCentredSigmoid) == 3);

// One head module, weights as in the checkpoint: bbox_head.<name>.0.{weight,bias} and
// bbox_head.<name>.2.{weight,bias}. From a model: name, out_channels and activations of a
// topology's HeadModule, in_channels = head_in_channels, hidden_channels = head_channels.
struct HeadModuleParams {
  std::string name;  // "center_pred", "xy_pred", ... (see head_module_shapes)
  int in_channels = 128;
  int hidden_channels = 128;
  int out_channels = 0;
  std::vector<HeadActivation> activations;  // one per output channel
  std::vector<float> hidden_weight;         // .0.weight [hidden][in][3][3]
  std::vector<float> hidden_bias;           // .0.bias [hidden]
  std::vector<float> out_weight;            // .2.weight [out][hidden][1][1]
  std::vector<float> out_bias;              // .2.bias [out]
};

// A module's names, channels and activations from the model topology (Topology::head,
// head_in_channels, head_channels); the weights are left to fill from the model's tensors.
HeadModuleParams head_module_params(const HeadModule& module, int in_channels, int hidden_channels);

// The modules of a variant with names, channel counts and activations filled in (weights
// empty), in spec order. Split: center_pred (C, sigmoid), xy_pred (2, sigmoid), z_pred (1),
// dim_pred (3), dir_pred (2, tanh), corner_pred (C, sigmoid). Merge: center_pred (C, sigmoid),
// reg_pred (8: sigmoid dx dy, none z l w h, tanh cos sin), corner_pred (C, sigmoid).
std::vector<HeadModuleParams> head_module_shapes(HeadVariant variant, int classes,
                                                 int in_channels = 128, int hidden_channels = 128);

class Head {
 public:
  // Validates and repacks the weights once; plans the hidden map and one planar output per
  // module in `arena` for a fixed height x width (the arena owner allocates).
  // Strips of at most max_strip_rows output rows (0: the whole map when the epilogue is fused,
  // else kDefaultMaxStripRows); the buffers are planned for the tallest strip.
  Head(rt::Context& context, const std::vector<HeadModuleParams>& modules, int height, int width,
       rt::BufferArena& arena, std::optional<Conv2dTunables> tunables = std::nullopt,
       int max_strip_rows = 0, bool fuse_epilogue = true);

  // input: CHW8 {in_channels, height, width}. Enqueues the wide 3x3 conv and the 1x1s.
  void run(const rt::Buffer<float>& input);

  int module_count() const { return static_cast<int>(modules_.size()); }
  const std::string& module_name(int m) const { return modules_.at(static_cast<size_t>(m)).name; }
  int out_channels(int m) const { return modules_.at(static_cast<size_t>(m)).out_channels; }
  // Index of the module with this name; std::out_of_range if none.
  int module_index(std::string_view name) const;
  // Planar [out_channels(m)][height][width] float, after the activation.
  rt::Buffer<float> output(int m) const;
  int height() const { return height_; }
  int width() const { return width_; }
  // Multiply-adds x 2 of one run (3x3 and 1x1 convs).
  double flops() const;

  // Output rows per strip (the last strip may be shorter).
  int strip_rows() const { return strip_rows_; }
  // Whether the 1x1s run fused into the conv's Winograd output transform (see above).
  bool fused_epilogue() const { return fused_; }

  static constexpr size_t kLocalSize = 64;
  static constexpr int kOutChunk = 4;
  // Unfused, KITTI's 400 rows in 3 strips: hidden map + scratch ~350 MB instead of ~1 GB, for
  // ~3% more 3x3 work (docs/benchmarks.md, "Device memory": 2 strips would not meet the 600 MB
  // goal).
  static constexpr int kDefaultMaxStripRows = 144;

 private:
  struct Module {
    std::string name;
    int out_channels;
    int block_offset;  // first channel block of this module in the hidden map
    int hidden_blocks;
    rt::Buffer<float> weight;
    rt::Buffer<float> bias;
    rt::Buffer<int32_t> activation;
    rt::BufferId<float> output;
    // winograd_output_head, when fused_, taking fused_out_chunk = out_channels (at most
    // kOutChunk) channels per work-item, so no accumulator is spent on padding.
    cl::Kernel fused;
    int fused_out_chunk = 0;
  };
  rt::Context& context_;
  rt::BufferArena& arena_;
  int height_;
  int width_;
  int in_channels_;
  double flops_ = 0.0;
  // Input rows [first, last) of the strip with output rows [row0, row0 + rows).
  struct Strip {
    int row0, rows, first, last;
  };
  Strip strip(int row0) const;
  void run_1x1(const rt::Buffer<float>& hidden, const Strip& strip);
  // Arguments first .. first + 4 of both 1x1 kernels: the module's weights, bias, activations,
  // output channel count and output map.
  void set_module_args(cl::Kernel& kernel, cl_uint first, const Module& m) const;
  // The fused epilogue of one chunk of the conv on the strip `s` (rows input rows).
  void run_fused(const Conv2d::WinogradChunk& chunk, const Strip& s, int rows);

  int strip_rows_ = 0;
  std::optional<Conv2d> wide_;
  rt::BufferId<float> hidden_;
  rt::BufferId<float> strip_input_;  // planned only when there is more than one strip
  std::vector<Module> modules_;
  cl::Kernel kernel_;
  bool fused_ = false;
};

}  // namespace cn3d
