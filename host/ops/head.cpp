#include "host/ops/head.h"

#include <span>
#include <stdexcept>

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
           int width, rt::BufferArena& arena, std::optional<Conv2dTunables> tunables)
    : context_(context), arena_(arena), height_(height), width_(width) {
  if (modules.empty()) throw std::invalid_argument("Head: no modules");
  if (height <= 0 || width <= 0) throw std::invalid_argument("Head: empty map");
  in_channels_ = modules.front().in_channels;
  const size_t pixels = static_cast<size_t>(height) * static_cast<size_t>(width);

  // The wide 3x3 conv: every module's hidden channels, each padded to a whole channel block
  // (zero weights and bias, so LeakyReLU keeps them exactly 0), so a module's slice starts on a
  // block boundary.
  Conv2dParams wide;
  wide.in_channels = in_channels_;
  wide.kernel_size = 3;
  wide.leaky_relu = true;
  int blocks = 0;
  for (const auto& m : modules) {
    validate(m, in_channels_);
    blocks += (m.hidden_channels + kChannelBlock - 1) / kChannelBlock;
  }
  wide.out_channels = blocks * kChannelBlock;
  const size_t per_out = static_cast<size_t>(in_channels_) * 9;
  wide.weight.assign(static_cast<size_t>(wide.out_channels) * per_out, 0.0f);
  wide.bias.assign(static_cast<size_t>(wide.out_channels), 0.0f);

  kernel_ =
      context.kernel("head.cl", "head_1x1", rt::BuildOptions().define("OUT_CHUNK", kOutChunk));
  auto& queue = context.queue();
  int offset = 0;
  for (const auto& m : modules) {
    const int hidden_blocks = (m.hidden_channels + kChannelBlock - 1) / kChannelBlock;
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
    Module mod{m.name,
               m.out_channels,
               offset,
               hidden_blocks,
               rt::Buffer<float>(context, weight.size(), CL_MEM_READ_ONLY),
               rt::Buffer<float>(context, bias.size(), CL_MEM_READ_ONLY),
               rt::Buffer<int32_t>(context, activation.size(), CL_MEM_READ_ONLY),
               arena.plan<float>("head_" + m.name, static_cast<size_t>(m.out_channels) * pixels)};
    mod.weight.write(queue, std::span<const float>(weight));
    mod.bias.write(queue, std::span<const float>(bias));
    mod.activation.write(queue, std::span<const int32_t>(activation));
    modules_.push_back(std::move(mod));
    flops_ += 2.0 * static_cast<double>(pixels) *
              (9.0 * in_channels_ * m.hidden_channels + 1.0 * m.hidden_channels * m.out_channels);
    offset += hidden_blocks;
  }
  wide_.emplace(context, wide, tunables);
  wide_->reserve(height, width);  // the Winograd scratch, now rather than on the first run
  hidden_ = arena.plan<float>("head_hidden", wide_->output_shape(height, width).padded_size());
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
  auto hidden = arena_.get(hidden_);
  wide_->run(input, height_, width_, hidden);
  const size_t pixels = static_cast<size_t>(height_) * static_cast<size_t>(width_);
  rt::check(kernel_.setArg(0, hidden.cl()), "clSetKernelArg(hidden)");
  rt::check(kernel_.setArg(3, static_cast<cl_int>(pixels)), "clSetKernelArg(pixels)");
  for (auto& m : modules_) {
    auto out = arena_.get(m.output);
    rt::check(kernel_.setArg(1, static_cast<cl_int>(m.block_offset)), "clSetKernelArg(offset)");
    rt::check(kernel_.setArg(2, static_cast<cl_int>(m.hidden_blocks)), "clSetKernelArg(blocks)");
    rt::check(kernel_.setArg(4, m.weight.cl()), "clSetKernelArg(weight)");
    rt::check(kernel_.setArg(5, m.bias.cl()), "clSetKernelArg(bias)");
    rt::check(kernel_.setArg(6, m.activation.cl()), "clSetKernelArg(activation)");
    rt::check(kernel_.setArg(7, static_cast<cl_int>(m.out_channels)), "clSetKernelArg(out)");
    rt::check(kernel_.setArg(8, out.cl()), "clSetKernelArg(output)");
    const size_t chunks = (static_cast<size_t>(m.out_channels) + kOutChunk - 1) / kOutChunk;
    context_.enqueue(kernel_, "head_1x1", cl::NDRange(round_up(pixels, kLocalSize), chunks),
                     cl::NDRange(kLocalSize, 1));
  }
}

}  // namespace cn3d
