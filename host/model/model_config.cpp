#include "host/model/model_config.h"

#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>

#include "host/model/strict_json.h"

namespace cn3d {
namespace {

using json = nlohmann::json;

// Config documents are small: bound the text and the nesting before parsing.
constexpr size_t kMaxConfigBytes = 1 << 20;
constexpr int kMaxConfigDepth = 4;
constexpr int kMaxChannels = 1024;
constexpr int kMaxTopK = 4096;
// The dense maps must stay allocatable: the voxel grid's BEV plane (W x H) and depth.
constexpr int64_t kMaxBevCells = int64_t{1} << 24;  // 7.4x KITTI's 1408 x 1600
constexpr int64_t kMaxGridDepth = 512;
constexpr int kMaxBevChannels = 4096;

[[noreturn]] void invalid(const std::string& field, const std::string& why) {
  throw ModelConfigError("model config: " + field + " " + why);
}

std::string short_dump(const json& value) {
  std::string text = value.dump();
  return text.size() > 60 ? text.substr(0, 57) + "..." : text;
}

// A JSON object whose keys are consumed one by one; finish() rejects any key not consumed.
class Fields {
 public:
  Fields(const json& object, std::string path) : object_(object), path_(std::move(path)) {
    if (!object_.is_object())
      invalid(path_.empty() ? "document" : path_, "must be an object, got " + short_dump(object));
  }
  std::string field(const std::string& key) const {
    return path_.empty() ? key : path_ + "." + key;
  }
  const json* optional(const std::string& key) {
    used_.insert(key);
    const auto it = object_.find(key);
    return it == object_.end() ? nullptr : &*it;
  }
  const json& required(const std::string& key) {
    const json* value = optional(key);
    if (!value) invalid(field(key), "is missing");
    return *value;
  }
  void finish() const {
    for (const auto& [key, unused] : object_.items())
      if (!used_.count(key)) invalid(field(key), "is not a known key");
  }

 private:
  const json& object_;
  std::string path_;
  std::set<std::string> used_;
};

int64_t get_integer(const json& value, const std::string& field, int64_t min, int64_t max) {
  if (!value.is_number_integer()) invalid(field, "must be an integer, got " + short_dump(value));
  if (value.is_number_unsigned() &&
      value.get<uint64_t>() > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()))
    invalid(field, "must be in " + std::to_string(min) + ".." + std::to_string(max));
  const int64_t number = value.get<int64_t>();
  if (number < min || number > max)
    invalid(field, "must be in " + std::to_string(min) + ".." + std::to_string(max) + ", got " +
                       std::to_string(number));
  return number;
}

int get_int(const json& value, const std::string& field, int min, int max) {
  return static_cast<int>(get_integer(value, field, min, max));
}

float get_float(const json& value, const std::string& field) {
  if (!value.is_number()) invalid(field, "must be a number, got " + short_dump(value));
  const double number = value.get<double>();
  if (!std::isfinite(number) || std::fabs(number) > std::numeric_limits<float>::max())
    invalid(field, "must be a finite float32 number");
  return static_cast<float>(number);
}

bool get_bool(const json& value, const std::string& field) {
  if (!value.is_boolean()) invalid(field, "must be true or false, got " + short_dump(value));
  return value.get<bool>();
}

const std::string& get_string(const json& value, const std::string& field) {
  if (!value.is_string()) invalid(field, "must be a string, got " + short_dump(value));
  return value.get_ref<const std::string&>();
}

template <typename Enum, size_t N>
Enum get_enum(const json& value, const std::string& field,
              const std::array<std::pair<const char*, Enum>, N>& names) {
  const std::string& text = get_string(value, field);
  std::string allowed;
  for (const auto& [name, e] : names) {
    if (text == name) return e;
    allowed += (allowed.empty() ? "" : ", ") + std::string(name);
  }
  invalid(field, "must be one of " + allowed + ", got \"" + text + "\"");
}

template <size_t N>
std::array<float, N> get_floats(const json& value, const std::string& field) {
  if (!value.is_array() || value.size() != N)
    invalid(field,
            "must be an array of " + std::to_string(N) + " numbers, got " + short_dump(value));
  std::array<float, N> out{};
  for (size_t i = 0; i < N; ++i)
    out[i] = get_float(value[i], field + "[" + std::to_string(i) + "]");
  return out;
}

constexpr std::array<std::pair<const char*, HeadVariant>, 2> kHeadNames = {
    {{"split", HeadVariant::kSplit}, {"merge", HeadVariant::kMerge}}};
constexpr std::array<std::pair<const char*, KsWarpForm>, 3> kKsWarpNames = {
    {{"paper", KsWarpForm::kPaper}, {"code", KsWarpForm::kCode}, {"off", KsWarpForm::kOff}}};
constexpr std::array<std::pair<const char*, BoxConvention>, 2> kBoxNames = {
    {{"paper", BoxConvention::kPaper}, {"code", BoxConvention::kCode}}};
constexpr std::array<std::pair<const char*, XyOffset>, 2> kXyOffsetNames = {
    {{"unit", XyOffset::kUnit}, {"centred", XyOffset::kCentred}}};
constexpr const char* kTopologyName = "centernet3d";

template <typename Enum, size_t N>
std::string_view name_of(Enum value, const std::array<std::pair<const char*, Enum>, N>& names) {
  for (const auto& [name, e] : names)
    if (e == value) return name;
  return "?";
}

bool valid_class_name(const std::string& name) {
  if (name.empty() || name.size() > 64) return false;
  for (const char c : name)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.'))
      return false;
  return true;
}

// Shortest decimal that reads back as the same float, as a JSON number.
json exact_float(float value) {
  char text[32];
  const auto result = std::to_chars(text, text + sizeof(text), value);
  return std::strtod(std::string(text, result.ptr).c_str(), nullptr);
}

int64_t conv_out(int64_t in, int kernel, int stride, int padding) {
  const int64_t span = in + 2 * padding - kernel;
  return span < 0 ? 0 : span / stride + 1;
}

}  // namespace

std::string_view to_string(HeadVariant value) { return name_of(value, kHeadNames); }
std::string_view to_string(KsWarpForm value) { return name_of(value, kKsWarpNames); }
std::string_view to_string(BoxConvention value) { return name_of(value, kBoxNames); }
std::string_view to_string(XyOffset value) { return name_of(value, kXyOffsetNames); }

void ModelConfig::validate() const {
  if (classes.empty() || num_classes() > kMaxModelClasses)
    invalid("classes", "must list 1 to " + std::to_string(kMaxModelClasses) + " class names");
  std::set<std::string> seen;
  for (size_t i = 0; i < classes.size(); ++i) {
    const std::string field = "classes[" + std::to_string(i) + "]";
    if (!valid_class_name(classes[i]))
      invalid(field,
              "must be 1 to 64 characters of A-Z a-z 0-9 _ - . (got \"" + classes[i] + "\")");
    if (!seen.insert(classes[i]).second) invalid(field, "repeats \"" + classes[i] + "\"");
  }
  try {
    voxel.validate();
  } catch (const std::invalid_argument& error) {
    // "voxel config: voxel_size.x must ..." names the field under "voxelization".
    std::string what = error.what();
    const std::string prefix = "voxel config: ";
    if (what.rfind(prefix, 0) == 0) what = "voxelization." + what.substr(prefix.size());
    throw ModelConfigError("model config: " + what);
  }
  if (voxel.num_point_features < 4)
    invalid("voxelization.num_point_features", "must be at least 4 (x, y, z, reflectance)");
  const GridShape grid = grid_shape(voxel);
  if (grid.width % 8 != 0 || grid.height % 8 != 0)
    invalid("voxelization.voxel_size",
            "gives a grid of W " + std::to_string(grid.width) + " x H " +
                std::to_string(grid.height) +
                " voxels; both must be multiples of 8 (the head maps are exactly W/4 x H/4)");
  if (grid.width * grid.height > kMaxBevCells || grid.depth > kMaxGridDepth)
    invalid("voxelization.voxel_size",
            "gives a grid of " + std::to_string(grid.width) + " x " + std::to_string(grid.height) +
                " x " + std::to_string(grid.depth) +
                " voxels, over the runtime's limit (W x H <= " + std::to_string(kMaxBevCells) +
                ", D <= " + std::to_string(kMaxGridDepth) + ")");

  for (size_t i = 0; i < 4; ++i)
    if (network.encoder_channels[i] < 1 || network.encoder_channels[i] > kMaxChannels)
      invalid("network.encoder_channels[" + std::to_string(i) + "]",
              "must be in 1.." + std::to_string(kMaxChannels));
  if (network.backbone_channels < 1 || network.backbone_channels > kMaxChannels)
    invalid("network.backbone_channels", "must be in 1.." + std::to_string(kMaxChannels));
  if (network.head_channels < 1 || network.head_channels > kMaxChannels)
    invalid("network.head_channels", "must be in 1.." + std::to_string(kMaxChannels));
  if (!(network.batch_norm_eps > 0.0f && network.batch_norm_eps <= 1.0f))
    invalid("network.batch_norm_eps", "must be in (0, 1]");
  if (!(network.leaky_relu_slope >= 0.0f && network.leaky_relu_slope < 1.0f))
    invalid("network.leaky_relu_slope", "must be in [0, 1)");

  if (!(decode.score_threshold >= 0.0f && decode.score_threshold <= 2.0f))
    invalid("decode.score_threshold", "must be in [0, 2]");
  if (decode.top_k < 1 || decode.top_k > kMaxTopK)
    invalid("decode.top_k", "must be in 1.." + std::to_string(kMaxTopK));
  if (decode.code_yaw_offset && decode.box_convention != BoxConvention::kCode)
    invalid("decode.code_yaw_offset", "applies only to box_convention \"code\"");

  // The encoder must leave at least one cell on every axis.
  const Topology topology = make_topology(*this);
  for (const auto& layer : topology.encoder)
    for (int a = 0; a < 3; ++a)
      if (layer.output_dhw[a] < 1)
        invalid("voxelization", "gives a grid of depth " + std::to_string(grid.depth) +
                                    " that the encoder reduces to nothing at " + layer.prefix +
                                    " (the depth must be at least 17 voxels)");
  if (topology.bev_channels > kMaxBevChannels)
    invalid("network.encoder_channels[3]",
            "x the encoder's output depth gives " + std::to_string(topology.bev_channels) +
                " BEV channels (limit " + std::to_string(kMaxBevChannels) + ")");
}

ModelConfig parse_model_config(std::string_view json_text) {
  if (json_text.size() > kMaxConfigBytes)
    invalid("document", "is larger than " + std::to_string(kMaxConfigBytes) + " bytes");
  json root;
  try {
    root = parse_strict_json(json_text, "model config", kMaxConfigDepth);
  } catch (const JsonError& error) {
    throw ModelConfigError(error.what());
  }
  ModelConfig config;
  Fields top(root, "");
  const int64_t version = get_integer(top.required("version"), "version", 0, 1'000'000);
  if (version != kModelFormatVersion)
    invalid("version", "is " + std::to_string(version) + "; this runtime reads version " +
                           std::to_string(kModelFormatVersion));
  if (const json* name = top.optional("name")) config.name = get_string(*name, "name");
  if (config.name.size() > 256) invalid("name", "is longer than 256 characters");

  const json& classes = top.required("classes");
  if (!classes.is_array()) invalid("classes", "must be an array of class names");
  for (size_t i = 0; i < classes.size() && i <= static_cast<size_t>(kMaxModelClasses); ++i)
    config.classes.push_back(get_string(classes[i], "classes[" + std::to_string(i) + "]"));

  {
    Fields v(top.required("voxelization"), "voxelization");
    config.voxel.num_point_features =
        get_int(v.required("num_point_features"), v.field("num_point_features"), 0, 1 << 20);
    config.voxel.point_range = get_floats<6>(v.required("point_range"), v.field("point_range"));
    config.voxel.voxel_size = get_floats<3>(v.required("voxel_size"), v.field("voxel_size"));
    config.voxel.max_points_per_voxel =
        get_int(v.required("max_points_per_voxel"), v.field("max_points_per_voxel"), 0, 1 << 30);
    config.voxel.max_voxels = get_int(v.required("max_voxels"), v.field("max_voxels"), 0, 1 << 30);
    v.finish();
  }
  {
    Fields n(top.required("network"), "network");
    const std::string& topology = get_string(n.required("topology"), n.field("topology"));
    if (topology != kTopologyName)
      invalid(n.field("topology"),
              "must be \"" + std::string(kTopologyName) + "\", got \"" + topology + "\"");
    NetworkConfig& net = config.network;
    if (const json* widths = n.optional("encoder_channels")) {
      if (!widths->is_array() || widths->size() != 4)
        invalid(n.field("encoder_channels"), "must be an array of 4 integers");
      for (size_t i = 0; i < 4; ++i)
        net.encoder_channels[i] = get_int(
            (*widths)[i], n.field("encoder_channels[" + std::to_string(i) + "]"), 1, kMaxChannels);
    }
    if (const json* value = n.optional("backbone_channels"))
      net.backbone_channels = get_int(*value, n.field("backbone_channels"), 1, kMaxChannels);
    if (const json* value = n.optional("head_channels"))
      net.head_channels = get_int(*value, n.field("head_channels"), 1, kMaxChannels);
    net.head = get_enum(n.required("head"), n.field("head"), kHeadNames);
    if (const json* value = n.optional("velocity"))
      net.velocity = get_bool(*value, n.field("velocity"));
    if (const json* value = n.optional("batch_norm_eps"))
      net.batch_norm_eps = get_float(*value, n.field("batch_norm_eps"));
    if (const json* value = n.optional("leaky_relu_slope"))
      net.leaky_relu_slope = get_float(*value, n.field("leaky_relu_slope"));
    n.finish();
  }
  {
    Fields d(top.required("decode"), "decode");
    DecodeConfig& dec = config.decode;
    dec.kswarp = get_enum(d.required("kswarp"), d.field("kswarp"), kKsWarpNames);
    dec.box_convention =
        get_enum(d.required("box_convention"), d.field("box_convention"), kBoxNames);
    if (const json* value = d.optional("code_yaw_offset"))
      dec.code_yaw_offset = get_bool(*value, d.field("code_yaw_offset"));
    if (const json* value = d.optional("xy_offset"))
      dec.xy_offset = get_enum(*value, d.field("xy_offset"), kXyOffsetNames);
    if (const json* value = d.optional("score_threshold"))
      dec.score_threshold = get_float(*value, d.field("score_threshold"));
    if (const json* value = d.optional("top_k"))
      dec.top_k = get_int(*value, d.field("top_k"), 1, kMaxTopK);
    d.finish();
  }
  top.finish();
  config.validate();
  return config;
}

ModelConfig load_model_config(const std::filesystem::path& path) {
  std::error_code error;
  if (!std::filesystem::is_regular_file(path, error))
    throw ModelConfigError(path.string() + ": no such config file");
  if (std::filesystem::file_size(path, error) > kMaxConfigBytes)
    throw ModelConfigError(path.string() + ": config file larger than " +
                           std::to_string(kMaxConfigBytes) + " bytes");
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  if (!in) throw ModelConfigError(path.string() + ": cannot read");
  try {
    return parse_model_config(text.str());
  } catch (const ModelConfigError& e) {
    throw ModelConfigError(path.string() + ": " + e.what());
  }
}

std::string to_json(const ModelConfig& config, int indent) {
  const VoxelGridConfig& v = config.voxel;
  const NetworkConfig& n = config.network;
  const DecodeConfig& d = config.decode;
  json range = json::array(), size = json::array();
  for (const float x : v.point_range) range.push_back(exact_float(x));
  for (const float x : v.voxel_size) size.push_back(exact_float(x));
  json root = {
      {"version", kModelFormatVersion},
      {"name", config.name},
      {"classes", config.classes},
      {"voxelization",
       {{"num_point_features", v.num_point_features},
        {"point_range", range},
        {"voxel_size", size},
        {"max_points_per_voxel", v.max_points_per_voxel},
        {"max_voxels", v.max_voxels}}},
      {"network",
       {{"topology", kTopologyName},
        {"encoder_channels", n.encoder_channels},
        {"backbone_channels", n.backbone_channels},
        {"head_channels", n.head_channels},
        {"head", to_string(n.head)},
        {"velocity", n.velocity},
        {"batch_norm_eps", exact_float(n.batch_norm_eps)},
        {"leaky_relu_slope", exact_float(n.leaky_relu_slope)}}},
      {"decode",
       {{"kswarp", to_string(d.kswarp)},
        {"box_convention", to_string(d.box_convention)},
        {"code_yaw_offset", d.code_yaw_offset},
        {"xy_offset", to_string(d.xy_offset)},
        {"score_threshold", exact_float(d.score_threshold)},
        {"top_k", d.top_k}}},
  };
  return root.dump(indent);
}

Topology make_topology(const ModelConfig& config) {
  Topology t;
  const GridShape grid = grid_shape(config.voxel);
  t.grid_dhw = {grid.depth, grid.height, grid.width};
  const auto& c = config.network.encoder_channels;

  std::array<int64_t, 3> dhw = t.grid_dhw;
  int channels = config.voxel.num_point_features;
  const auto add = [&](const std::string& stage, int index, SparseConvKind kind, int out,
                       const std::string& rulebook, std::array<int, 3> kernel = {3, 3, 3},
                       std::array<int, 3> stride = {1, 1, 1},
                       std::array<int, 3> padding = {1, 1, 1}) {
    SparseConvLayer layer;
    layer.prefix = "middle_encoder." + stage + "." + std::to_string(index);
    layer.bn_prefix = "middle_encoder." + stage + "." + std::to_string(index + 1);
    layer.kind = kind;
    layer.in_channels = channels;
    layer.out_channels = out;
    layer.kernel = kernel;
    layer.stride = kind == SparseConvKind::kSubmanifold ? std::array<int, 3>{1, 1, 1} : stride;
    layer.padding = kind == SparseConvKind::kSubmanifold ? std::array<int, 3>{1, 1, 1} : padding;
    layer.rulebook = rulebook;
    if (kind == SparseConvKind::kStrided)
      for (int a = 0; a < 3; ++a)
        dhw[a] = conv_out(dhw[a], layer.kernel[a], layer.stride[a], layer.padding[a]);
    layer.output_dhw = dhw;
    channels = out;
    t.encoder.push_back(layer);
  };
  const auto subm = SparseConvKind::kSubmanifold;
  const auto strided = SparseConvKind::kStrided;
  add("conv0", 0, subm, c[0], "subm0");
  add("conv0", 3, subm, c[0], "subm0");
  add("down0", 0, strided, c[1], "down0", {3, 3, 3}, {2, 2, 2});
  add("conv1", 0, subm, c[1], "subm1");
  add("conv1", 3, subm, c[1], "subm1");
  add("down1", 0, strided, c[2], "down1", {3, 3, 3}, {2, 2, 2});
  for (int i : {0, 3, 6}) add("conv2", i, subm, c[2], "subm2");
  add("down2", 0, strided, c[3], "down2", {3, 3, 3}, {2, 2, 2});
  for (int i : {0, 3, 6}) add("conv3", i, subm, c[3], "subm3");
  add("down3", 0, strided, c[3], "down3", {3, 1, 1}, {2, 1, 1}, {0, 0, 0});
  t.encoder_output_dhw = dhw;
  t.bev_channels = static_cast<int>(std::min<int64_t>(c[3] * dhw[0], INT32_MAX));
  t.bev_height = dhw[1];
  t.bev_width = dhw[2];

  const int b = config.network.backbone_channels;
  for (int i = 0; i < 4; ++i) {
    Conv2dLayer conv;
    conv.prefix = "backbone.blocks.0." + std::to_string(3 * i);
    conv.bn_prefix = "backbone.blocks.0." + std::to_string(3 * i + 1);
    conv.in_channels = i == 0 ? t.bev_channels : b;
    conv.out_channels = b;
    t.backbone_blocks.push_back(conv);
  }
  t.offset_mask_conv = {
      "backbone.deblocks.0.0.conv.offset_mask_conv", "", b, 27, 3, 1, 1, true, false};
  t.dcn = {"backbone.deblocks.0.0.conv.dcnv2",
           "backbone.deblocks.0.0.actf.0",
           b,
           b,
           3,
           1,
           1,
           true,
           true};
  t.deconv = {"backbone.deblocks.0.1", "backbone.deblocks.0.2", b, b, 2, 2, 0, false, true};
  t.head_height = 2 * t.bev_height;
  t.head_width = 2 * t.bev_width;
  t.head_in_channels = b;
  t.head_channels = config.network.head_channels;

  const int classes = config.num_classes();
  const auto module = [](std::string name, std::vector<Activation> activation) {
    return HeadModule{std::move(name), static_cast<int>(activation.size()), std::move(activation)};
  };
  using A = Activation;
  const std::vector<A> heatmap(static_cast<size_t>(classes), A::kSigmoid);
  const A offset = config.decode.xy_offset == XyOffset::kCentred ? A::kCentredSigmoid : A::kSigmoid;
  if (config.network.head == HeadVariant::kSplit) {
    t.head.push_back(module("center_pred", heatmap));
    t.head.push_back(module("xy_pred", {offset, offset}));
    t.head.push_back(module("z_pred", {A::kNone}));
    t.head.push_back(module("dim_pred", {A::kNone, A::kNone, A::kNone}));
    t.head.push_back(module("dir_pred", {A::kTanh, A::kTanh}));
    t.head.push_back(module("corner_pred", heatmap));
    if (config.network.velocity) t.head.push_back(module("vel_pred", {A::kNone, A::kNone}));
  } else {
    std::vector<A> reg = {offset,   offset,   A::kNone, A::kNone,
                          A::kNone, A::kNone, A::kTanh, A::kTanh};
    if (config.network.velocity) reg.insert(reg.end(), {A::kNone, A::kNone});
    t.head.push_back(module("center_pred", heatmap));
    t.head.push_back(module("reg_pred", reg));
    t.head.push_back(module("corner_pred", heatmap));
  }
  return t;
}

}  // namespace cn3d
