// Head outputs for the decoding tests: random and hand-built host maps (ref::HostHead) and their
// upload to the device in the Split or the Merge head's buffer layout.
#pragma once

#include <vector>

#include "host/decode/decode_params.h"
#include "host/ops/kswarp_peaks.h"
#include "runtime/context.h"
#include "tests/reference/kswarp_peaks.h"

namespace cn3d::test {

enum class HeadVariant { split, merge };

// The device buffers of one head and the HeadOutputs that points into them.
struct DeviceHead {
  std::vector<rt::Buffer<float>> buffers;
  HeadOutputs outputs;
};

// Uploads `head` in the buffer layout of the variant, with the channel orders of the regression
// form (code form: dims (w, l, h), direction (sin, cos)).
DeviceHead upload_head(rt::Context& context, const ref::HostHead& head, HeadVariant variant,
                       BoxConvention form);

struct RandomHeadOptions {
  // Box sizes up to this many times the map's larger side (so corners often fall outside).
  float max_size_in_maps = 1.5f;
  // 0: heatmaps uniform in [0, 1); n > 0: heatmaps quantized to k / n and constant over random
  // 1..3-pixel patches, which makes plateaus of equal values.
  int heatmap_levels = 0;
  float cell = 0.2f;  // metres per pixel, for the sizes
};

ref::HostHead random_head(unsigned seed, int num_classes, int rows, int cols,
                          const RandomHeadOptions& options = {});

}  // namespace cn3d::test
