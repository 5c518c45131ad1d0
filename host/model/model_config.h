// The model config: everything the runtime needs to run one CenterNet3D model, stored as a JSON
// string under the safetensors metadata key "centernet3d.config" (schema: docs/model-format.md).
// Parsing is strict: unknown keys, wrong types, values out of range and inconsistent grids are
// ModelConfigError naming the field.
#pragma once

#include <array>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "host/voxel/voxel_grid.h"

namespace cn3d {

struct ModelConfigError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

inline constexpr const char* kModelConfigMetadataKey = "centernet3d.config";
inline constexpr int kModelFormatVersion = 1;

// The most classes a model may have: the KSWarp peak kernel keeps every class's rows in
// registers (host/ops/kswarp_peaks.cpp checks its own input against this too), so a config it
// could not decode is refused when read, not when the first Detector is built.
inline constexpr int kMaxModelClasses = 32;

// Head variants of the paper: Split (six modules, what the training code implements) and Merge
// (center, one 8-channel box regression, corner).
enum class HeadVariant { kSplit, kMerge };
// KSWarp confidence (spec §5): the paper's bilinear 5-keypoint mean, the training code's form
// (center + mean of 4 nearest corner reads), or off (confidence = center heatmap).
enum class KsWarpForm { kPaper, kCode, kOff };
// Box regression convention (spec §5): paper (l, w, h), (cos, sin) of the LiDAR heading, z of
// the center; code (mmdetection3d 0.8): (w, l, h), (sin r, cos r) of KITTI's rotation_y r, z of
// the bottom face.
enum class BoxConvention { kPaper, kCode };
// Activation of the sub-pixel centre offset (dx, dy; both decode as x = (col + dx) · cell +
// x_min): unit (spec §4: sigmoid, dx in [0, 1), the pixel the centre falls in) or centred
// (sigmoid − 0.5, dx in [−0.5, 0.5), the pixel nearest to the centre). Centred is what
// tools/train's paper-form targets regress (docs/training.md, "Targets"); a unit offset cannot
// reach them whenever the centre lies in the lower half of that pixel's step.
enum class XyOffset { kUnit, kCentred };

std::string_view to_string(HeadVariant value);
std::string_view to_string(KsWarpForm value);
std::string_view to_string(BoxConvention value);
std::string_view to_string(XyOffset value);

// The one topology this runtime executes ("centernet3d": spec §2-§4) with its channel widths.
struct NetworkConfig {
  // Output channels of encoder stages conv0, conv1, conv2, conv3 (the down-convs go from one
  // stage's width to the next; down3 keeps conv3's width).
  std::array<int, 4> encoder_channels{16, 32, 64, 64};
  int backbone_channels = 128;  // 2D backbone blocks, DCNv2 and the transposed conv
  int head_channels = 128;      // the 3x3 conv of every head module
  HeadVariant head = HeadVariant::kSplit;
  bool velocity = false;  // a 2-channel velocity output (vx, vy in m/s; nuScenes)
  float batch_norm_eps = 1e-3f;
  float leaky_relu_slope = 0.01f;
};

struct DecodeConfig {
  KsWarpForm kswarp = KsWarpForm::kPaper;
  BoxConvention box_convention = BoxConvention::kPaper;
  // Code convention only: reproduce the training code's KITTI export, whose rotation_y is
  // r - pi/2 (90 degrees off its own target, spec §5). Default false: theta = -r - pi/2.
  bool code_yaw_offset = false;
  XyOffset xy_offset = XyOffset::kUnit;  // the head's dx, dy activation (see XyOffset)
  float score_threshold = 0.1f;          // a peak is kept when its confidence exceeds this
  int top_k = 50;                        // peaks kept over all classes
  // Output stride of the head maps relative to the voxel grid (fixed by the topology).
  static constexpr int kOutputStride = 4;
};

struct ModelConfig {
  std::string name;                  // free text, e.g. "kitti-car-code"
  std::vector<std::string> classes;  // C names; heatmap channel c is classes[c]
  // Point range, voxel size, max points per voxel, max voxels and point features per point.
  VoxelGridConfig voxel;
  NetworkConfig network;
  DecodeConfig decode;

  int num_classes() const { return static_cast<int>(classes.size()); }
  // Throws ModelConfigError naming the field (the voxel part via VoxelGridConfig::validate).
  void validate() const;
};

// Parses and validates a config JSON document. Unknown or missing keys, wrong types, values out
// of range: ModelConfigError naming the field ("model config: decode.top_k must be ...").
ModelConfig parse_model_config(std::string_view json_text);
// Reads a config file (e.g. models/kitti-car-code.json) and parses it.
ModelConfig load_model_config(const std::filesystem::path& path);
// The canonical JSON text of a config: every field written, floats in their shortest exact
// form; parse_model_config(to_json(c)) reproduces c exactly.
std::string to_json(const ModelConfig& config, int indent = -1);

// ---- The layer list the config implies (spec §2-§4), for the executor and the tensor list.

enum class SparseConvKind { kSubmanifold, kStrided };

struct SparseConvLayer {
  std::string prefix;     // checkpoint prefix of the weight, e.g. "middle_encoder.conv0.0"
  std::string bn_prefix;  // its BatchNorm, e.g. "middle_encoder.conv0.1"
  SparseConvKind kind = SparseConvKind::kSubmanifold;
  int in_channels = 0;
  int out_channels = 0;
  std::array<int, 3> kernel{3, 3, 3};  // (D, H, W)
  std::array<int, 3> stride{1, 1, 1};
  std::array<int, 3> padding{1, 1, 1};
  std::string rulebook;                 // layers with the same key share one rulebook
  std::array<int64_t, 3> output_dhw{};  // output grid extent (D, H, W)
};

struct Conv2dLayer {
  std::string prefix;     // weight at prefix + ".weight", bias (if any) at prefix + ".bias"
  std::string bn_prefix;  // empty when the conv has no BatchNorm
  int in_channels = 0;
  int out_channels = 0;
  int kernel = 3;
  int stride = 1;
  int padding = 1;
  bool bias = false;
  bool leaky_relu = true;  // LeakyReLU after the (BatchNorm of the) conv
};

// kCentredSigmoid: sigmoid − 0.5 (XyOffset::kCentred's dx, dy).
enum class Activation { kNone, kSigmoid, kTanh, kCentredSigmoid };

// One head module: Conv2d(head_channels, 3x3, bias) + LeakyReLU + Conv2d(1x1, bias) + activation
// per output channel. Checkpoint names: bbox_head.<name>.0.{weight,bias} and .2.{weight,bias}.
struct HeadModule {
  std::string name;  // "center_pred", "xy_pred", ..., "reg_pred", "vel_pred"
  int out_channels = 0;
  std::vector<Activation> activation;  // one per output channel
};

struct Topology {
  std::vector<SparseConvLayer> encoder;  // 14 layers in execution order
  std::array<int64_t, 3> grid_dhw{};     // the voxel grid (D, H, W)
  std::array<int64_t, 3> encoder_output_dhw{};
  int bev_channels = 0;  // encoder channels x encoder output depth (channel = c * D + d)
  int64_t bev_height = 0;
  int64_t bev_width = 0;
  std::vector<Conv2dLayer> backbone_blocks;  // 4 convs 3x3 at BEV resolution
  Conv2dLayer offset_mask_conv;              // 27 channels: 18 offsets + 9 mask logits
  Conv2dLayer dcn;                           // DCNv2 weight/bias, BN at deblocks.0.0.actf.0
  Conv2dLayer deconv;                        // ConvTranspose2d k2 s2; weight [Cin, Cout, 2, 2]
  int64_t head_height = 0;                   // 2 x BEV: grid / 4
  int64_t head_width = 0;
  int head_in_channels = 0;
  int head_channels = 0;
  std::vector<HeadModule> head;
};

// The layers and map sizes of a (validated) config. Grids whose encoder output would be empty:
// ModelConfigError.
Topology make_topology(const ModelConfig& config);

}  // namespace cn3d
