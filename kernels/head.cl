// Second half of the CenterNet3D head modules (spec §4): the 1x1 conv with bias of one module,
// reading that module's slice of the wide hidden map (CHW8, after the fused 3x3 + bias +
// LeakyReLU of host/ops/conv2d), then the per-channel output activation, written PLANAR
// [out_channels][H][W] for the KSWarp / decode kernel.
#include "common.cl"

// Output channels per work-item.
#ifndef OUT_CHUNK
#define OUT_CHUNK 4
#endif

// hidden: CHW8 map of hidden_plane pixels per channel block (a row strip of the head's map, or
// all of it), the module's channels at blocks block_offset .. block_offset + hidden_blocks.
// The work-items cover `pixels` pixels from pixel hidden_first of the hidden map, written from
// pixel out_first of the output planes of out_plane pixels.
// weights: [out_channels padded to OUT_CHUNK][hidden_blocks * 8] (zero for padding).
// bias: [padded out]. activation: [padded out] 0 none, 1 sigmoid, 2 tanh, 3 sigmoid − 0.5.
// Global size: (pixels rounded up to the local size, ceil(out_channels / OUT_CHUNK)).
__kernel void head_1x1(__global const float* restrict hidden, const int block_offset,
                       const int hidden_blocks, const int pixels,
                       __global const float* restrict weights, __global const float* restrict bias,
                       __global const int* restrict activation, const int out_channels,
                       __global float* restrict output, const int hidden_plane,
                       const int hidden_first, const int out_plane, const int out_first) {
  const int pix = (int)get_global_id(0);
  const int co0 = (int)get_global_id(1) * OUT_CHUNK;
  if (pix >= pixels) return;
  float8 acc[OUT_CHUNK];
  _Pragma("unroll") for (int j = 0; j < OUT_CHUNK; ++j) acc[j] = (float8)(0.0f);
  __global const float* h = hidden + ((size_t)block_offset * hidden_plane + hidden_first + pix) * 8;
  __global const float* w = weights + (size_t)co0 * hidden_blocks * 8;
  for (int b = 0; b < hidden_blocks; ++b) {
    const float8 v = vload8(0, h + (size_t)b * hidden_plane * 8);
    _Pragma("unroll") for (int j = 0; j < OUT_CHUNK; ++j) acc[j] =
        fma(v, vload8((size_t)j * hidden_blocks + b, w), acc[j]);
  }
  _Pragma("unroll") for (int j = 0; j < OUT_CHUNK; ++j) {
    const int co = co0 + j;
    if (co < out_channels)
      output[(size_t)co * out_plane + out_first + pix] =
          head_output(acc[j], bias[co], activation[co]);
  }
}
