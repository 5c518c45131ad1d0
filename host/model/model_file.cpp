#include "host/model/model_file.h"

#include <cmath>
#include <cstdio>
#include <set>

#include "host/util/rng.h"

namespace cn3d {
namespace {

[[noreturn]] void fail(const std::string& source, const std::string& message) {
  throw ModelFileError(source + ": " + message);
}

void add_batch_norm(std::vector<TensorSpec>& specs, const std::string& prefix, int channels) {
  for (const char* field : {"weight", "bias", "running_mean", "running_var"})
    specs.push_back({prefix + "." + field, DType::kF32, {channels}});
  specs.push_back({prefix + ".num_batches_tracked", DType::kI64, {}});
}

void add_conv2d(std::vector<TensorSpec>& specs, const Conv2dLayer& conv) {
  specs.push_back({conv.prefix + ".weight",
                   DType::kF32,
                   {conv.out_channels, conv.in_channels, conv.kernel, conv.kernel}});
  if (conv.bias) specs.push_back({conv.prefix + ".bias", DType::kF32, {conv.out_channels}});
  if (!conv.bn_prefix.empty()) add_batch_norm(specs, conv.bn_prefix, conv.out_channels);
}

bool ends_with(std::string_view text, std::string_view suffix) {
  return text.size() >= suffix.size() && text.substr(text.size() - suffix.size()) == suffix;
}

double sparse_active_taps(const std::string& name) {
  static const std::pair<const char*, double> kTaps[] = {
      {"middle_encoder.conv0.", 5.0},  {"middle_encoder.down0.", 3.0},
      {"middle_encoder.conv1.", 13.0}, {"middle_encoder.down1.", 7.0},
      {"middle_encoder.conv2.", 17.0}, {"middle_encoder.down2.", 10.0},
      {"middle_encoder.conv3.", 17.0}, {"middle_encoder.down3.", 2.0}};
  for (const auto& [prefix, taps] : kTaps)
    if (name.rfind(prefix, 0) == 0) return taps;
  return 9.0;
}

}  // namespace

int64_t TensorSpec::element_count() const {
  int64_t count = 1;
  for (const int64_t dim : shape) count *= dim;
  return count;
}

std::vector<TensorSpec> expected_tensors(const ModelConfig& config) {
  const Topology t = make_topology(config);
  std::vector<TensorSpec> specs;
  for (const auto& layer : t.encoder) {
    specs.push_back({layer.prefix + ".weight",
                     DType::kF32,
                     {layer.kernel[0], layer.kernel[1], layer.kernel[2], layer.in_channels,
                      layer.out_channels}});
    add_batch_norm(specs, layer.bn_prefix, layer.out_channels);
  }
  for (const auto& conv : t.backbone_blocks) add_conv2d(specs, conv);
  add_conv2d(specs, t.offset_mask_conv);
  add_conv2d(specs, t.dcn);
  specs.push_back({t.deconv.prefix + ".weight",
                   DType::kF32,
                   {t.deconv.in_channels, t.deconv.out_channels, 2, 2}});
  add_batch_norm(specs, t.deconv.bn_prefix, t.deconv.out_channels);
  for (const auto& module : t.head) {
    const std::string prefix = "bbox_head." + module.name;
    specs.push_back(
        {prefix + ".0.weight", DType::kF32, {t.head_channels, t.head_in_channels, 3, 3}});
    specs.push_back({prefix + ".0.bias", DType::kF32, {t.head_channels}});
    specs.push_back(
        {prefix + ".2.weight", DType::kF32, {module.out_channels, t.head_channels, 1, 1}});
    specs.push_back({prefix + ".2.bias", DType::kF32, {module.out_channels}});
  }
  return specs;
}

Model::Model(ModelConfig config, ModelWeights weights, std::string source)
    : source_(std::move(source)), config_(std::move(config)), weights_(std::move(weights)) {
  try {
    config_.validate();
  } catch (const ModelConfigError& error) {
    fail(source_, error.what());
  }
  topology_ = make_topology(config_);
  specs_ = expected_tensors(config_);
  std::set<std::string, std::less<>> expected;
  for (const auto& spec : specs_) {
    expected.insert(spec.name);
    shapes_[spec.name] = spec.shape;
    const auto it = weights_.find(spec.name);
    if (it == weights_.end()) fail(source_, "missing tensor '" + spec.name + "'");
    if (static_cast<int64_t>(it->second.size()) != spec.element_count())
      fail(source_, "tensor '" + spec.name + "' has " + std::to_string(it->second.size()) +
                        " values, expected " + shape_string(spec.shape));
    for (const float value : it->second)
      if (!std::isfinite(value)) fail(source_, "tensor '" + spec.name + "' holds NaN or Inf");
    if (ends_with(spec.name, ".running_var") || spec.dtype == DType::kI64)
      for (const float value : it->second)
        if (value < 0.0f) fail(source_, "tensor '" + spec.name + "' holds a negative value");
    if (spec.dtype == DType::kI64)
      for (const float value : it->second)
        if (value != std::floor(value))
          fail(source_, "tensor '" + spec.name + "' must hold integers");
  }
  for (const auto& [name, unused] : weights_)
    if (!expected.count(name))
      fail(source_, "unexpected tensor '" + name + "' (not part of a " +
                        std::string(to_string(config_.network.head)) + "-head model with " +
                        std::to_string(config_.num_classes()) + " classes" +
                        (config_.network.velocity ? " and velocity" : "") + ")");
}

Model Model::load(const std::filesystem::path& path) {
  return from_safetensors(SafetensorsFile::read(path));
}

Model Model::from_safetensors(const SafetensorsFile& file) {
  const std::string& source = file.source();
  const auto meta = file.metadata().find(kModelConfigMetadataKey);
  if (meta == file.metadata().end())
    fail(source, std::string("no model config (metadata key \"") + kModelConfigMetadataKey +
                     "\" is missing): not a CenterNet3D model file");
  ModelConfig config;
  try {
    config = parse_model_config(meta->second);
  } catch (const ModelConfigError& error) {
    throw ModelConfigError(source + ": " + error.what());
  }
  // Dtype and shape first, against the file's own entries, so the message can say both.
  const std::vector<TensorSpec> specs = expected_tensors(config);
  ModelWeights weights;
  size_t missing = 0;
  std::string first_missing;
  for (const auto& spec : specs) {
    const TensorEntry* entry = file.find(spec.name);
    if (!entry) {
      if (missing++ == 0) first_missing = spec.name;
      continue;
    }
    if (entry->dtype != spec.dtype)
      fail(source, "tensor '" + spec.name + "' has dtype " + std::string(dtype_name(entry->dtype)) +
                       ", expected " + std::string(dtype_name(spec.dtype)));
    if (entry->shape != spec.shape)
      fail(source, "tensor '" + spec.name + "' has shape " + shape_string(entry->shape) +
                       ", expected " + shape_string(spec.shape) + " for this config");
    if (spec.dtype == DType::kF32) {
      weights.emplace(spec.name, file.read_f32(*entry));
    } else {
      const std::vector<int64_t> values = file.read_i64(*entry);
      weights.emplace(spec.name, std::vector<float>(values.begin(), values.end()));
      for (const int64_t value : values)
        if (value < 0) fail(source, "tensor '" + spec.name + "' holds a negative value");
    }
  }
  if (missing)
    fail(source, "missing tensor '" + first_missing + "'" +
                     (missing > 1 ? " (and " + std::to_string(missing - 1) + " more)" : ""));
  for (const auto& entry : file.tensors())
    if (!weights.count(entry.name)) weights.emplace(entry.name, std::vector<float>{});
  return Model(std::move(config), std::move(weights), source);
}

std::span<const float> Model::tensor(std::string_view name) const {
  const auto it = weights_.find(name);
  if (it == weights_.end()) fail(source_, "the model has no tensor '" + std::string(name) + "'");
  return it->second;
}

const std::vector<int64_t>& Model::shape(std::string_view name) const {
  const auto it = shapes_.find(name);
  if (it == shapes_.end()) fail(source_, "the model has no tensor '" + std::string(name) + "'");
  return it->second;
}

BatchNorm Model::batch_norm(std::string_view prefix) const {
  const std::string p(prefix);
  if (!has(p + ".running_var")) fail(source_, "the model has no BatchNorm '" + p + "'");
  const auto copy = [&](const char* field) {
    const auto values = tensor(p + "." + field);
    return std::vector<float>(values.begin(), values.end());
  };
  BatchNorm bn;
  bn.weight = copy("weight");
  bn.bias = copy("bias");
  bn.running_mean = copy("running_mean");
  bn.running_var = copy("running_var");
  bn.eps = config_.network.batch_norm_eps;
  return bn;
}

std::vector<std::byte> serialize_model(const Model& model) {
  std::vector<TensorToWrite> tensors;
  for (const auto& spec : model.tensor_specs()) {
    const auto values = model.tensor(spec.name);
    if (spec.dtype == DType::kF32) {
      tensors.push_back(f32_tensor(spec.name, spec.shape, values));
    } else {
      const std::vector<int64_t> integers(values.begin(), values.end());
      tensors.push_back(i64_tensor(spec.name, spec.shape, integers));
    }
  }
  return serialize_safetensors(tensors, {{kModelConfigMetadataKey, to_json(model.config())}});
}

void write_model_file(const std::filesystem::path& path, const Model& model) {
  const std::vector<std::byte> bytes = serialize_model(model);
  std::FILE* out = std::fopen(path.string().c_str(), "wb");
  if (!out) throw ModelFileError(path.string() + ": cannot open for writing");
  const size_t written = std::fwrite(bytes.data(), 1, bytes.size(), out);
  if (std::fclose(out) != 0 || written != bytes.size())
    throw ModelFileError(path.string() + ": write failed");
}

ModelWeights random_model_weights(const ModelConfig& config, uint64_t seed) {
  config.validate();
  const Topology t = make_topology(config);
  const bool code_boxes = config.decode.box_convention == BoxConvention::kCode;
  ModelWeights weights;
  for (const auto& spec : expected_tensors(config)) {
    SplitMix64 rng(fnv1a64(spec.name) ^ (seed * 0xD1B54A32D192ED03ull + 0x632BE59BD9B4E019ull));
    std::vector<float> values(static_cast<size_t>(spec.element_count()));
    const auto fill = [&](float lo, float hi) {
      for (float& v : values) v = rng.uniform(lo, hi);
    };
    const std::string& name = spec.name;
    const bool head = name.rfind("bbox_head.", 0) == 0;
    const bool head_out = head && (ends_with(name, ".2.weight") || ends_with(name, ".2.bias"));
    if (spec.dtype == DType::kI64) {
      // num_batches_tracked: unused at inference; a plausible count.
      std::fill(values.begin(), values.end(), 1000.0f);
    } else if (ends_with(name, ".running_var")) {
      fill(0.5f, 1.5f);
    } else if (ends_with(name, ".running_mean")) {
      fill(-0.1f, 0.1f);
    } else if (spec.shape.size() == 1 && !head &&
               name.find("offset_mask_conv") == std::string::npos &&
               name.find("dcnv2") == std::string::npos) {
      // BatchNorm affine parameters.
      if (ends_with(name, ".weight"))
        fill(0.8f, 1.2f);
      else
        fill(-0.1f, 0.1f);
    } else if (spec.shape.size() == 1) {
      // Conv biases: small, except the head outputs' priors below.
      fill(-0.05f, 0.05f);
      if (head_out) {
        const std::string module = name.substr(10, name.find('.', 10) - 10);
        if (module == "center_pred" || module == "corner_pred") {
          // Prior 0.1: -log((1 - 0.1) / 0.1). The code uses -7.94 (prior 3.6e-4), which with
          // random features leaves no pixel above the 0.1 threshold; 0.1 gives detections.
          std::fill(values.begin(), values.end(), -2.1972246f);
        } else if (module == "z_pred") {
          values[0] = code_boxes ? -1.6f : -0.8f;  // bottom face vs center of a car on the road
        } else if (module == "dim_pred") {
          const float l = 3.9f, w = 1.6f, h = 1.56f;
          values = code_boxes ? std::vector<float>{w, l, h} : std::vector<float>{l, w, h};
        } else if (module == "reg_pred") {
          const float l = 3.9f, w = 1.6f, h = 1.56f;
          values[2] = code_boxes ? -1.6f : -0.8f;
          values[3] = code_boxes ? w : l;
          values[4] = code_boxes ? l : w;
          values[5] = h;
        }
      }
    } else {
      // Conv weights: Kaiming-uniform, bound sqrt(6 / fan_in), for LeakyReLU(0.01) ~ ReLU.
      double fan_in = 1.0;
      double gain = 1.0;
      if (spec.shape.size() == 5) {
        // Sparse [kD, kH, kW, Cin, Cout]: only the active taps of a window contribute. Mean
        // active taps per output site, measured on KITTI frame 000000 (velodyne_reduced):
        // subm0 4.6, down0 2.6, subm1 13, down1 6.9, subm2 17, down2 10, subm3 17, down3 1.6.
        fan_in = static_cast<double>(spec.shape[3]) * sparse_active_taps(name);
      } else if (name.find("deblocks.0.1.") != std::string::npos) {
        fan_in = static_cast<double>(spec.shape[0]);  // k2 s2: one tap per input channel
      } else {
        fan_in = static_cast<double>(spec.shape[1] * spec.shape[2] * spec.shape[3]);
      }
      if (head_out) gain = 0.5;  // raw regressions: keep them near their biases
      if (name.find("offset_mask_conv") != std::string::npos) gain = 0.1;  // offsets ~ 0.1 px
      const float bound = static_cast<float>(gain * std::sqrt(6.0 / fan_in));
      fill(-bound, bound);
      if (name == t.encoder.front().prefix + ".weight") {
        // Raw point features (x up to 70 m): divide x, y, z by the half-extent of the range
        // so the first layer sees values of order 1.
        const int64_t cin = spec.shape[3], cout = spec.shape[4];
        for (size_t i = 0; i < values.size(); ++i) {
          const int64_t feature = static_cast<int64_t>(i) / cout % cin;
          if (feature < 3) {
            const auto a = static_cast<size_t>(feature);
            const float half =
                0.5f * (config.voxel.point_range[a + 3] - config.voxel.point_range[a]);
            values[i] /= half;
          }
        }
      }
    }
    weights.emplace(name, std::move(values));
  }
  return weights;
}

}  // namespace cn3d
