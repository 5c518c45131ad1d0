// The memory layout of every dense feature map on the device (the BEV map, the 2D backbone's
// maps, the head inputs): channel-blocked, [C/8][H][W][8], "CHW8".
//
// Why: a work-item of a conv kernel loads and stores eight channels of one pixel as one float8
// (PoCL vectorizes explicit float8 reliably, scalar loops not; a GPU reads them as one 32-byte
// transaction), and a 3x3 window stays contiguous along W for every channel block. Channel
// counts that are not a multiple of 8 are padded with channels that are exactly zero, so a
// kernel never needs a tail case on the channel axis. Planar C,H,W (what --dump writes) is a
// host-side conversion.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

namespace cn3d {

inline constexpr int kChannelBlock = 8;

// The accumulator widths of the kernels that take ACC_VEC (kernels/common.cl): one channel
// block, or two adjacent ones for devices whose native float vector is 16 wide.
inline constexpr bool is_accumulator_width(int floats) {
  return floats == kChannelBlock || floats == 2 * kChannelBlock;
}

struct FeatureMapShape {
  int channels = 0;
  int height = 0;
  int width = 0;

  int channel_blocks() const { return (channels + kChannelBlock - 1) / kChannelBlock; }
  int padded_channels() const { return channel_blocks() * kChannelBlock; }
  // Floats the device buffer holds, padding channels included.
  size_t padded_size() const {
    return static_cast<size_t>(padded_channels()) * static_cast<size_t>(height) *
           static_cast<size_t>(width);
  }
  // Index of (channel, row, col) in the CHW8 buffer.
  size_t index(int c, int y, int x) const {
    const size_t block = static_cast<size_t>(c / kChannelBlock);
    return ((block * static_cast<size_t>(height) + static_cast<size_t>(y)) *
                static_cast<size_t>(width) +
            static_cast<size_t>(x)) *
               kChannelBlock +
           static_cast<size_t>(c % kChannelBlock);
  }
};

// Planar [C][H][W] to CHW8 (padding channels zero) and back.
std::vector<float> planar_to_blocked(std::span<const float> planar, const FeatureMapShape& shape);
std::vector<float> blocked_to_planar(std::span<const float> blocked, const FeatureMapShape& shape);

}  // namespace cn3d
