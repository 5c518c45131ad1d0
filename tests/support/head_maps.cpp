#include "tests/support/head_maps.h"

#include <algorithm>
#include <random>

namespace cn3d::test {
namespace {

rt::Buffer<float> upload(rt::Context& context, const std::vector<std::vector<float>*>& planes) {
  std::vector<float> data;
  for (const auto* plane : planes) data.insert(data.end(), plane->begin(), plane->end());
  rt::Buffer<float> buffer(context, data.size());
  buffer.write(context.queue(), data);
  return buffer;
}

}  // namespace

DeviceHead upload_head(rt::Context& context, const ref::HostHead& host, HeadVariant variant,
                       BoxConvention form) {
  auto head = host;  // the planes are passed by pointer below
  const bool code = form == BoxConvention::kCode;
  auto* first_dim = code ? &head.width : &head.length;
  auto* second_dim = code ? &head.length : &head.width;
  auto* first_dir = code ? &head.dir_sin : &head.dir_cos;
  auto* second_dir = code ? &head.dir_cos : &head.dir_sin;
  DeviceHead device;
  auto center = upload(context, {&head.center});
  auto corner = upload(context, {&head.corner});
  if (variant == HeadVariant::split) {
    auto xy = upload(context, {&head.dx, &head.dy});
    auto z = upload(context, {&head.z});
    auto dim = upload(context, {first_dim, second_dim, &head.height});
    auto dir = upload(context, {first_dir, second_dir});
    device.outputs = split_head_outputs(center, corner, xy, z, dim, dir, form, head.num_classes,
                                        head.rows, head.cols);
    device.buffers = {center, corner, xy, z, dim, dir};
  } else {
    auto reg = upload(context, {&head.dx, &head.dy, &head.z, first_dim, second_dim, &head.height,
                                first_dir, second_dir});
    device.outputs =
        merge_head_outputs(center, reg, corner, form, head.num_classes, head.rows, head.cols);
    device.buffers = {center, reg, corner};
  }
  return device;
}

ref::HostHead random_head(unsigned seed, int num_classes, int rows, int cols,
                          const RandomHeadOptions& options) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  std::uniform_real_distribution<float> signed_unit(-1.0f, 1.0f);
  ref::HostHead head;
  head.num_classes = num_classes;
  head.rows = rows;
  head.cols = cols;
  const size_t plane = static_cast<size_t>(rows) * static_cast<size_t>(cols);
  const size_t maps = plane * static_cast<size_t>(num_classes);

  auto heatmap = [&] {
    std::vector<float> map(maps);
    if (options.heatmap_levels <= 0) {
      for (auto& value : map) value = unit(rng);
      return map;
    }
    // Random patches of 1..3 x 1..3 pixels of one level, painted over each other.
    std::uniform_int_distribution<int> level(0, options.heatmap_levels);
    std::uniform_int_distribution<int> extent(1, 3);
    for (auto& value : map)
      value = static_cast<float>(level(rng)) / static_cast<float>(options.heatmap_levels);
    for (int c = 0; c < num_classes; ++c) {
      for (size_t patch = 0; patch < plane / 3; ++patch) {
        const int r0 = std::uniform_int_distribution<int>(0, rows - 1)(rng);
        const int c0 = std::uniform_int_distribution<int>(0, cols - 1)(rng);
        const int h = extent(rng), w = extent(rng);
        const float value =
            static_cast<float>(level(rng)) / static_cast<float>(options.heatmap_levels);
        for (int r = r0; r < std::min(rows, r0 + h); ++r)
          for (int q = c0; q < std::min(cols, c0 + w); ++q)
            map[(static_cast<size_t>(c) * rows + r) * cols + q] = value;
      }
    }
    return map;
  };
  head.center = heatmap();
  head.corner = heatmap();

  const float max_size =
      options.max_size_in_maps * static_cast<float>(std::max(rows, cols)) * options.cell;
  std::uniform_real_distribution<float> size(-0.05f * max_size, max_size);  // a few negative
  std::uniform_real_distribution<float> z(-3.0f, 1.0f);
  auto fill = [&](std::vector<float>& values, auto&& draw) {
    values.resize(plane);
    for (auto& value : values) value = draw();
  };
  fill(head.dx, [&] { return unit(rng); });
  fill(head.dy, [&] { return unit(rng); });
  fill(head.z, [&] { return z(rng); });
  fill(head.length, [&] { return size(rng); });
  fill(head.width, [&] { return size(rng); });
  fill(head.height, [&] { return 0.5f + 2.0f * unit(rng); });
  fill(head.dir_cos, [&] { return signed_unit(rng); });
  fill(head.dir_sin, [&] { return signed_unit(rng); });
  // Some exact axis-aligned and degenerate directions.
  for (size_t p = 0; p < plane; p += 17) {
    head.dir_sin[p] = 0.0f;
    if (p % 3 == 0) head.dir_cos[p] = 0.0f;
  }
  return head;
}

}  // namespace cn3d::test
