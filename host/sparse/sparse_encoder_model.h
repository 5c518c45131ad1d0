// The sparse encoder's layer list and weights from a model (host/model): the bridge the
// network executor uses to build a SparseEncoder from a model file.
#pragma once

#include <vector>

#include "host/model/model_config.h"
#include "host/model/model_file.h"
#include "host/sparse/sparse_encoder.h"

namespace cn3d {

// The encoder layers of the topology (prefixes, kinds, channels, geometry, rulebook keys) with
// the given LeakyReLU slope.
std::vector<SparseLayerSpec> sparse_encoder_layers(const Topology& topology,
                                                   float leaky_slope = 0.01f);
// The same for a model: its topology and the slope of its config.
std::vector<SparseLayerSpec> sparse_encoder_layers(const Model& model);

// Each layer's conv weight ([kD, kH, kW, Cin, Cout] as in the checkpoint) and BatchNorm (eps
// from the model config), in layer order.
std::vector<SparseLayerWeights> sparse_encoder_weights(const Model& model);

}  // namespace cn3d
