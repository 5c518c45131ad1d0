// A CenterNet3D model file: a safetensors file whose metadata holds the model config (JSON
// under "centernet3d.config") and whose tensors are the training checkpoint's state_dict
// (spec §6 names and shapes, BatchNorm statistics included). Loading checks every tensor
// against the list the config implies (expected_tensors) before anything is used: missing or
// extra tensors, wrong dtype or shape, non-finite values and negative variances are errors
// naming the tensor. Format: docs/model-format.md.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "host/model/model_config.h"
#include "host/model/safetensors.h"
#include "host/ops/batch_norm.h"

namespace cn3d {

struct ModelFileError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct TensorSpec {
  std::string name;
  DType dtype = DType::kF32;  // F32, except BatchNorm num_batches_tracked: I64 scalar
  std::vector<int64_t> shape;
  int64_t element_count() const;
};

// The tensors a model of `config` holds, in network order: the one list both the loader and
// random_model_weights follow. Sparse conv weights [kD, kH, kW, Cin, Cout] (spconv 1.x), Conv2d
// [Cout, Cin, k, k], ConvTranspose2d [Cin, Cout, 2, 2], BatchNorm weight, bias, running_mean,
// running_var [C] and num_batches_tracked [] (I64).
std::vector<TensorSpec> expected_tensors(const ModelConfig& config);

// Tensor values by name, all as float (I64 tensors converted; they must hold integers).
using ModelWeights = std::map<std::string, std::vector<float>, std::less<>>;

class Model {
 public:
  // Reads and validates a model file. Any problem: an exception derived from
  // std::runtime_error (SafetensorsError, ModelConfigError or ModelFileError) naming the file
  // and the tensor or config field.
  static Model load(const std::filesystem::path& path);
  static Model from_safetensors(const SafetensorsFile& file);
  // A model from memory (random weights, tests); validated the same way as a file.
  Model(ModelConfig config, ModelWeights weights, std::string source = "model");

  const std::string& source() const { return source_; }
  const ModelConfig& config() const { return config_; }
  const Topology& topology() const { return topology_; }
  const std::vector<TensorSpec>& tensor_specs() const { return specs_; }

  bool has(std::string_view name) const { return weights_.find(name) != weights_.end(); }
  // Values in the checkpoint's layout (row-major over shape()). Unknown name: ModelFileError.
  std::span<const float> tensor(std::string_view name) const;
  const std::vector<int64_t>& shape(std::string_view name) const;
  // The BatchNorm at `prefix` (prefix.weight, .bias, .running_mean, .running_var), eps from
  // the config. Not a BatchNorm of this model: ModelFileError.
  BatchNorm batch_norm(std::string_view prefix) const;
  const ModelWeights& weights() const { return weights_; }

 private:
  std::string source_;
  ModelConfig config_;
  Topology topology_;
  std::vector<TensorSpec> specs_;
  std::map<std::string, std::vector<int64_t>, std::less<>> shapes_;
  ModelWeights weights_;
};

// Model file bytes / file for a config and its weights (validated first, as on load).
std::vector<std::byte> serialize_model(const Model& model);
void write_model_file(const std::filesystem::path& path, const Model& model);

// Deterministic random weights for `config` (same config and seed: identical values on every
// machine). Kaiming-uniform conv weights (fan-in estimated for sparse layers), BatchNorm with
// positive variances near 1, the first layer scaled to the point range, heatmap biases at a
// prior of 0.1, size and z biases at a car's. See docs/model-format.md.
ModelWeights random_model_weights(const ModelConfig& config, uint64_t seed);

}  // namespace cn3d
