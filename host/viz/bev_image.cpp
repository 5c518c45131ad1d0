#include "host/viz/bev_image.h"

#include <png.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <stdexcept>

namespace cn3d {

BevImage::BevImage(const BevImageOptions& options) : options_(options) {
  const float span_x = options.area[2] - options.area[0];
  const float span_y = options.area[3] - options.area[1];
  if (!(span_x > 0.0f) || !(span_y > 0.0f) || !(options.metres_per_pixel > 0.0f))
    throw std::invalid_argument("BEV image: empty area or non-positive resolution");
  height_ = static_cast<int>(std::ceil(span_x / options.metres_per_pixel));
  width_ = static_cast<int>(std::ceil(span_y / options.metres_per_pixel));
  if (static_cast<int64_t>(height_) * width_ > 64'000'000)
    throw std::invalid_argument("BEV image: more than 64 megapixels");
  rgb_.assign(static_cast<size_t>(width_) * static_cast<size_t>(height_) * 3, 0);
}

std::array<int, 2> BevImage::to_pixel(float x, float y) const {
  // Row 0 is the far edge (x_max), column 0 the left edge (y_max).
  const float row = (options_.area[2] - x) / options_.metres_per_pixel;
  const float col = (options_.area[3] - y) / options_.metres_per_pixel;
  // A far point (1e30 m is a valid float in a point file) or a wild box would overflow the int
  // cast, which is undefined: pin such values far outside the image instead, where nothing is
  // drawn and line() still sees a bounded length.
  const auto bounded = [](float v) {
    constexpr float kFar = 16'777'216.0f;  // 2^24 pixels
    return std::isnan(v) ? -kFar : std::clamp(v, -kFar, kFar);
  };
  return {static_cast<int>(std::floor(bounded(row))), static_cast<int>(std::floor(bounded(col)))};
}

void BevImage::set(int row, int col, std::array<uint8_t, 3> rgb) {
  if (row < 0 || col < 0 || row >= height_ || col >= width_) return;
  std::copy(rgb.begin(), rgb.end(), rgb_.begin() + (static_cast<long>(row) * width_ + col) * 3);
}

std::array<uint8_t, 3> BevImage::pixel(int row, int col) const {
  const auto* p = rgb_.data() + (static_cast<size_t>(row) * width_ + col) * 3;
  return {p[0], p[1], p[2]};
}

void BevImage::draw_points(const PointCloud& cloud) {
  for (size_t i = 0; i < cloud.size(); ++i) {
    const auto p = cloud.point(i);
    const auto [row, col] = to_pixel(p[0], p[1]);
    if (row < 0 || col < 0 || row >= height_ || col >= width_) continue;
    // Brighter for higher points, so objects stand out from the ground.
    const float z = std::clamp((p[2] + 2.0f) / 3.0f, 0.0f, 1.0f);
    const auto grey = static_cast<uint8_t>(90.0f + 165.0f * z);
    auto* px = rgb_.data() + (static_cast<size_t>(row) * width_ + col) * 3;
    for (int c = 0; c < 3; ++c) px[c] = std::max(px[c], grey);
  }
}

void BevImage::line(std::array<int, 2> a, std::array<int, 2> b, std::array<uint8_t, 3> rgb) {
  // Bresenham; lines far outside the image are bounded by the image diagonal.
  int r0 = a[0], c0 = a[1];
  const int r1 = b[0], c1 = b[1];
  const int dr = std::abs(r1 - r0), dc = std::abs(c1 - c0);
  if (dr > 4 * (width_ + height_) || dc > 4 * (width_ + height_)) return;
  const int sr = r0 < r1 ? 1 : -1, sc = c0 < c1 ? 1 : -1;
  int error = dc - dr;
  while (true) {
    set(r0, c0, rgb);
    if (r0 == r1 && c0 == c1) break;
    const int e2 = 2 * error;
    if (e2 > -dr) {
      error -= dr;
      c0 += sc;
    }
    if (e2 < dc) {
      error += dc;
      r0 += sr;
    }
  }
}

void BevImage::draw_box(const BevBox& box, std::array<uint8_t, 3> rgb, bool heading) {
  const float c = std::cos(box.yaw), s = std::sin(box.yaw);
  const float hl = box.l / 2.0f, hw = box.w / 2.0f;
  const float corners[4][2] = {{hl, hw}, {hl, -hw}, {-hl, -hw}, {-hl, hw}};
  std::array<std::array<int, 2>, 4> px{};
  for (int i = 0; i < 4; ++i)
    px[i] = to_pixel(box.x + c * corners[i][0] - s * corners[i][1],
                     box.y + s * corners[i][0] + c * corners[i][1]);
  for (int i = 0; i < 4; ++i) line(px[i], px[(i + 1) % 4], rgb);
  if (heading) line(to_pixel(box.x, box.y), to_pixel(box.x + c * hl, box.y + s * hl), rgb);
}

void BevImage::write_png(const std::filesystem::path& path) const {
  std::unique_ptr<FILE, int (*)(FILE*)> file(std::fopen(path.c_str(), "wb"), &std::fclose);
  if (!file) throw std::runtime_error("cannot write BEV image " + path.string());
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!png || !info) {
    png_destroy_write_struct(&png, &info);
    throw std::runtime_error("libpng: out of memory");
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    throw std::runtime_error("libpng failed writing " + path.string());
  }
  png_init_io(png, file.get());
  png_set_IHDR(png, info, static_cast<png_uint_32>(width_), static_cast<png_uint_32>(height_), 8,
               PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (int row = 0; row < height_; ++row)
    png_write_row(png, rgb_.data() + static_cast<size_t>(row) * width_ * 3);
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
}

}  // namespace cn3d
