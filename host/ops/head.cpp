#include "host/ops/head.h"

#include <algorithm>
#include <span>
#include <stdexcept>
#include <string>
#include <utility>

#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {

namespace {

HeadModuleParams module_shape(std::string name, int in, int hidden,
                              std::vector<HeadActivation> activations) {
  HeadModuleParams m;
  m.name = std::move(name);
  m.in_channels = in;
  m.hidden_channels = hidden;
  m.out_channels = static_cast<int>(activations.size());
  m.activations = std::move(activations);
  return m;
}

std::vector<HeadActivation> repeat(HeadActivation a, int n) {
  return std::vector<HeadActivation>(static_cast<size_t>(n), a);
}

void validate(const HeadModuleParams& m, int in_channels) {
  const auto hidden = static_cast<size_t>(m.hidden_channels);
  const auto out = static_cast<size_t>(m.out_channels);
  const std::string what = "Head module " + m.name + ": ";
  if (m.in_channels != in_channels) throw std::invalid_argument(what + "in_channels differ");
  if (m.hidden_channels <= 0 || m.out_channels <= 0)
    throw std::invalid_argument(what + "channel counts must be positive");
  if (m.activations.size() != out)
    throw std::invalid_argument(what + "one activation per output channel");
  if (m.hidden_weight.size() != hidden * static_cast<size_t>(in_channels) * 9 ||
      m.hidden_bias.size() != hidden)
    throw std::invalid_argument(what + ".0 weight must be [hidden][in][3][3], bias [hidden]");
  if (m.out_weight.size() != out * hidden || m.out_bias.size() != out)
    throw std::invalid_argument(what + ".2 weight must be [out][hidden][1][1], bias [out]");
}

}  // namespace

HeadModuleParams head_module_params(const HeadModule& module, int in_channels,
                                    int hidden_channels) {
  if (module.activation.size() != static_cast<size_t>(module.out_channels))
    throw std::invalid_argument("head_module_params: one activation per output channel");
  return module_shape(module.name, in_channels, hidden_channels, module.activation);
}

std::vector<HeadModuleParams> head_module_shapes(HeadVariant variant, int classes, int in_channels,
                                                 int hidden_channels) {
  if (classes <= 0) throw std::invalid_argument("head_module_shapes: classes must be positive");
  using A = HeadActivation;
  const int in = in_channels, hid = hidden_channels;
  if (variant == HeadVariant::kSplit)
    return {module_shape("center_pred", in, hid, repeat(A::kSigmoid, classes)),
            module_shape("xy_pred", in, hid, repeat(A::kSigmoid, 2)),
            module_shape("z_pred", in, hid, repeat(A::kNone, 1)),
            module_shape("dim_pred", in, hid, repeat(A::kNone, 3)),
            module_shape("dir_pred", in, hid, repeat(A::kTanh, 2)),
            module_shape("corner_pred", in, hid, repeat(A::kSigmoid, classes))};
  return {module_shape("center_pred", in, hid, repeat(A::kSigmoid, classes)),
          module_shape("reg_pred", in, hid,
                       {A::kSigmoid, A::kSigmoid, A::kNone, A::kNone, A::kNone, A::kNone, A::kTanh,
                        A::kTanh}),
          module_shape("corner_pred", in, hid, repeat(A::kSigmoid, classes))};
}

Head::Head(rt::Context& context, const std::vector<HeadModuleParams>& modules, int height,
           int width, rt::BufferArena& arena, std::optional<Conv2dTunables> tunables,
           int max_strip_rows, bool fuse_epilogue)
    : context_(context), arena_(arena), height_(height), width_(width) {
  if (modules.empty()) throw std::invalid_argument("Head: no modules");
  if (height <= 0 || width <= 0) throw std::invalid_argument("Head: empty map");
  if (max_strip_rows < 0) throw std::invalid_argument("Head: max_strip_rows must be >= 0");
  in_channels_ = modules.front().in_channels;
  const size_t pixels = static_cast<size_t>(height) * static_cast<size_t>(width);

  // The wide 3x3 conv: every module's hidden channels, each padded to a whole channel block
  // (zero weights and bias, so LeakyReLU keeps them exactly 0), so a module's slice starts on a
  // block boundary.
  Conv2dParams wide;
  wide.in_channels = in_channels_;
  wide.kernel_size = 3;
  wide.leaky_relu = true;
  wide.head_epilogue_chunk = fuse_epilogue ? kOutChunk : 0;
  std::vector<std::pair<int, int>> spans;  // each module's {first, count} of channel blocks
  int blocks = 0;
  for (const auto& m : modules) {
    validate(m, in_channels_);
    spans.emplace_back(blocks, (m.hidden_channels + kChannelBlock - 1) / kChannelBlock);
    blocks += spans.back().second;
  }
  if (fuse_epilogue) wide.head_epilogue_modules = spans;
  wide.out_channels = blocks * kChannelBlock;
  const size_t per_out = static_cast<size_t>(in_channels_) * 9;
  wide.weight.assign(static_cast<size_t>(wide.out_channels) * per_out, 0.0f);
  wide.bias.assign(static_cast<size_t>(wide.out_channels), 0.0f);

  kernel_ =
      context.kernel("head.cl", "head_1x1", rt::BuildOptions().define("OUT_CHUNK", kOutChunk));
  auto& queue = context.queue();
  for (size_t i = 0; i < modules.size(); ++i) {
    const HeadModuleParams& m = modules[i];
    const auto [offset, hidden_blocks] = spans[i];
    const size_t first = static_cast<size_t>(offset) * kChannelBlock;
    std::copy(m.hidden_weight.begin(), m.hidden_weight.end(),
              wide.weight.begin() + static_cast<std::ptrdiff_t>(first * per_out));
    std::copy(m.hidden_bias.begin(), m.hidden_bias.end(),
              wide.bias.begin() + static_cast<std::ptrdiff_t>(first));

    const size_t padded_out =
        (static_cast<size_t>(m.out_channels) + kOutChunk - 1) / kOutChunk * kOutChunk;
    const size_t row = static_cast<size_t>(hidden_blocks) * kChannelBlock;
    std::vector<float> weight(padded_out * row, 0.0f), bias(padded_out, 0.0f);
    std::vector<int32_t> activation(padded_out, 0);
    for (size_t co = 0; co < static_cast<size_t>(m.out_channels); ++co) {
      for (size_t h = 0; h < static_cast<size_t>(m.hidden_channels); ++h)
        weight[co * row + h] = m.out_weight[co * static_cast<size_t>(m.hidden_channels) + h];
      bias[co] = m.out_bias[co];
      activation[co] = static_cast<int32_t>(m.activations[co]);
    }
    Module mod{
        m.name,
        m.out_channels,
        offset,
        hidden_blocks,
        rt::Buffer<float>(context, weight.size(), CL_MEM_READ_ONLY),
        rt::Buffer<float>(context, bias.size(), CL_MEM_READ_ONLY),
        rt::Buffer<int32_t>(context, activation.size(), CL_MEM_READ_ONLY),
        arena.plan_output<float>("head_" + m.name, static_cast<size_t>(m.out_channels) * pixels),
        cl::Kernel(),
        0};
    mod.weight.write(queue, std::span<const float>(weight));
    mod.bias.write(queue, std::span<const float>(bias));
    mod.activation.write(queue, std::span<const int32_t>(activation));
    modules_.push_back(std::move(mod));
    flops_ += 2.0 * static_cast<double>(pixels) *
              (9.0 * in_channels_ * m.hidden_channels + 1.0 * m.hidden_channels * m.out_channels);
  }
  wide_.emplace(context, wide, tunables);
  fused_ = wide_->head_epilogue();  // a Winograd conv whose chunks each hold whole modules
  // The fused kernels read head_1x1's weights, whose rows are padded to kOutChunk: any
  // out_chunk up to it reads only rows that exist.
  if (fused_)
    for (auto& m : modules_) {
      m.fused_out_chunk = std::min(m.out_channels, kOutChunk);
      m.fused = wide_->program_kernel("winograd_output_head");
    }

  // Balanced strips, each a whole number of the conv's output tiles tall.
  // Fused, there is no hidden map to bound (the Winograd scratch has its own bands), so the
  // default is the whole map: no halo rows computed twice, no strip copies.
  const int max_rows =
      max_strip_rows != 0 ? max_strip_rows : (fused_ ? height : kDefaultMaxStripRows);
  const int strips = (height + max_rows - 1) / max_rows;
  const int tile = wide_->output_tile_rows();
  strip_rows_ = strips == 1 ? height : ((height + strips - 1) / strips + tile - 1) / tile * tile;
  int tallest = 0;  // input rows of the tallest strip
  for (int row0 = 0; row0 < height; row0 += strip_rows_) {
    const Strip s = strip(row0);
    tallest = std::max(tallest, s.last - s.first);
  }
  wide_->reserve(tallest, width);  // the Winograd scratch, now rather than on the first run
  if (!fused_)
    hidden_ = arena.plan<float>("head_hidden", wide_->output_shape(tallest, width).padded_size());
  if (strip_rows_ < height)
    strip_input_ = arena.plan<float>("head_strip_input",
                                     FeatureMapShape{in_channels_, tallest, width}.padded_size());
}

Head::Strip Head::strip(int row0) const {
  const int rows = std::min(strip_rows_, height_ - row0);
  // Above: one output tile of the conv (row0 is a multiple of the tile, so is row0 - tile);
  // below: the one row the 3x3 window reaches.
  const int first = row0 == 0 ? 0 : row0 - wide_->output_tile_rows();
  return {row0, rows, first, std::min(height_, row0 + rows + 1)};
}

int Head::module_index(std::string_view name) const {
  for (size_t m = 0; m < modules_.size(); ++m)
    if (modules_[m].name == name) return static_cast<int>(m);
  throw std::out_of_range("Head: no module named " + std::string(name));
}

rt::Buffer<float> Head::output(int m) const {
  return arena_.get(modules_.at(static_cast<size_t>(m)).output);
}

double Head::flops() const { return flops_; }

void Head::run(const rt::Buffer<float>& input) {
  const FeatureMapShape in_shape{in_channels_, height_, width_};
  if (input.size() < in_shape.padded_size())
    throw std::invalid_argument("Head::run: input smaller than the CHW8 map (" +
                                std::to_string(input.size()) + " floats)");
  for (int row0 = 0; row0 < height_; row0 += strip_rows_) {
    const Strip s = strip(row0);
    const int rows = s.last - s.first;
    const rt::Buffer<float>* conv_input = &input;
    rt::Buffer<float> strip_input;
    if (rows != height_) {
      // The strip's rows of every channel block, packed as a CHW8 map `rows` tall: one copy
      // of contiguous rows per block (not clEnqueueCopyBufferRect, which PoCL 3.1 crashes on
      // for sub-buffers).
      strip_input = arena_.get(strip_input_);
      const size_t row_bytes = static_cast<size_t>(width_) * kChannelBlock * sizeof(float);
      const size_t bytes = row_bytes * static_cast<size_t>(rows);
      for (size_t block = 0; block < static_cast<size_t>(in_shape.channel_blocks()); ++block)
        rt::check(
            context_.queue().enqueueCopyBuffer(
                input.cl(), strip_input.cl(),
                row_bytes * (block * static_cast<size_t>(height_) + static_cast<size_t>(s.first)),
                bytes * block, bytes),
            "clEnqueueCopyBuffer(head strip)");
      conv_input = &strip_input;
    }
    if (fused_) {
      wide_->run_winograd(*conv_input, rows, width_,
                          [&](const Conv2d::WinogradChunk& chunk) { run_fused(chunk, s, rows); });
    } else {
      auto hidden = arena_.get(hidden_);
      wide_->run(*conv_input, rows, width_, hidden);
      run_1x1(hidden, s);
    }
  }
}

void Head::run_fused(const Conv2d::WinogradChunk& chunk, const Strip& s, int rows) {
  const size_t local = wide_->local_x();
  for (auto& m : modules_) {
    if (m.block_offset < chunk.first_block || m.block_offset >= chunk.first_block + chunk.blocks)
      continue;  // in another chunk (a module never spans two: see the constructor)
    cl::Kernel& k = m.fused;
    const auto arg = [&](cl_uint index, int value, const char* what) {
      rt::check(k.setArg(index, static_cast<cl_int>(value)), what);
    };
    rt::check(k.setArg(0, chunk.m.cl()), "clSetKernelArg(m)");
    rt::check(k.setArg(1, wide_->shift().cl()), "clSetKernelArg(shift)");
    arg(2, rows, "clSetKernelArg(height)");
    arg(3, width_, "clSetKernelArg(width)");
    arg(4, chunk.m_blocks, "clSetKernelArg(m_blocks)");
    arg(5, m.block_offset - chunk.first_block, "clSetKernelArg(local_block0)");
    arg(6, m.block_offset, "clSetKernelArg(block0)");
    arg(7, m.hidden_blocks, "clSetKernelArg(hidden_blocks)");
    arg(8, chunk.band_row0, "clSetKernelArg(band_row0)");
    arg(9, chunk.band_rows, "clSetKernelArg(band_rows)");
    set_module_args(k, 10, m);
    arg(15, height_ * width_, "clSetKernelArg(out_plane)");
    arg(16, s.row0 - s.first, "clSetKernelArg(keep_row0)");
    arg(17, s.rows, "clSetKernelArg(keep_rows)");
    arg(18, s.row0, "clSetKernelArg(out_row0)");
    arg(19, m.fused_out_chunk, "clSetKernelArg(out_chunk)");
    const size_t chunks =
        static_cast<size_t>((m.out_channels + m.fused_out_chunk - 1) / m.fused_out_chunk);
    context_.enqueue(
        k, "winograd_output_head",
        cl::NDRange(round_up(chunk.tiles_w, local), static_cast<size_t>(chunk.band_rows), chunks),
        cl::NDRange(local, 1, 1));
  }
}

void Head::set_module_args(cl::Kernel& kernel, cl_uint first, const Module& m) const {
  rt::check(kernel.setArg(first, m.weight.cl()), "clSetKernelArg(weight)");
  rt::check(kernel.setArg(first + 1, m.bias.cl()), "clSetKernelArg(bias)");
  rt::check(kernel.setArg(first + 2, m.activation.cl()), "clSetKernelArg(activation)");
  rt::check(kernel.setArg(first + 3, static_cast<cl_int>(m.out_channels)), "clSetKernelArg(out)");
  rt::check(kernel.setArg(first + 4, arena_.get(m.output).cl()), "clSetKernelArg(output)");
}

void Head::run_1x1(const rt::Buffer<float>& hidden, const Strip& s) {
  const size_t pixels = static_cast<size_t>(s.rows) * static_cast<size_t>(width_);
  const auto arg = [&](cl_uint index, int value, const char* what) {
    rt::check(kernel_.setArg(index, static_cast<cl_int>(value)), what);
  };
  rt::check(kernel_.setArg(0, hidden.cl()), "clSetKernelArg(hidden)");
  arg(3, s.rows * width_, "clSetKernelArg(pixels)");
  arg(9, (s.last - s.first) * width_, "clSetKernelArg(hidden_plane)");
  arg(10, (s.row0 - s.first) * width_, "clSetKernelArg(hidden_first)");
  arg(11, height_ * width_, "clSetKernelArg(out_plane)");
  arg(12, s.row0 * width_, "clSetKernelArg(out_first)");
  for (auto& m : modules_) {
    arg(1, m.block_offset, "clSetKernelArg(offset)");
    arg(2, m.hidden_blocks, "clSetKernelArg(blocks)");
    set_module_args(kernel_, 4, m);
    const size_t chunks = (static_cast<size_t>(m.out_channels) + kOutChunk - 1) / kOutChunk;
    context_.enqueue(kernel_, "head_1x1", cl::NDRange(round_up(pixels, kLocalSize), chunks),
                     cl::NDRange(kLocalSize, 1));
  }
}

}  // namespace cn3d
