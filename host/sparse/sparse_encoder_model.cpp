#include "host/sparse/sparse_encoder_model.h"

namespace cn3d {

std::vector<SparseLayerSpec> sparse_encoder_layers(const Topology& topology, float leaky_slope) {
  std::vector<SparseLayerSpec> layers;
  for (const SparseConvLayer& layer : topology.encoder) {
    SparseLayerSpec spec;
    spec.name = layer.prefix;
    spec.bn_prefix = layer.bn_prefix;
    spec.submanifold = layer.kind == SparseConvKind::kSubmanifold;
    spec.in_channels = layer.in_channels;
    spec.out_channels = layer.out_channels;
    spec.kernel = layer.kernel;
    spec.stride = layer.stride;
    spec.padding = layer.padding;
    spec.rulebook = layer.rulebook;
    spec.leaky_slope = leaky_slope;
    layers.push_back(std::move(spec));
  }
  return layers;
}

std::vector<SparseLayerSpec> sparse_encoder_layers(const Model& model) {
  return sparse_encoder_layers(model.topology(), model.config().network.leaky_relu_slope);
}

std::vector<SparseLayerWeights> sparse_encoder_weights(const Model& model) {
  std::vector<SparseLayerWeights> weights;
  for (const SparseLayerSpec& spec : sparse_encoder_layers(model)) {
    const auto w = model.tensor(spec.name + ".weight");
    weights.push_back({std::vector<float>(w.begin(), w.end()), model.batch_norm(spec.bn_prefix)});
  }
  return weights;
}

}  // namespace cn3d
