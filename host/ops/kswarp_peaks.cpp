#include "host/ops/kswarp_peaks.h"

#include <array>
#include <climits>
#include <stdexcept>
#include <string>

#include "host/model/model_config.h"
#include "host/ops/head.h"
#include "host/ops/launch.h"
#include "runtime/error.h"

namespace cn3d {
namespace {

HeadPlane plane(const rt::Buffer<float>& buffer, int channel) { return HeadPlane{buffer, channel}; }

int kernel_form(KsWarpForm form) {
  switch (form) {
    case KsWarpForm::kOff:
      return 0;
    case KsWarpForm::kPaper:
      return 1;
    case KsWarpForm::kCode:
      return 2;
  }
  return 1;
}

}  // namespace

namespace {

// The head outputs from the two heatmaps and the 8 regression quantities in RegressionIndex
// order.
HeadOutputs head_outputs(const rt::Buffer<float>& center, const rt::Buffer<float>& corner,
                         const std::array<HeadPlane, kRegCount>& reg, int num_classes, int rows,
                         int cols) {
  HeadOutputs head;
  head.num_classes = num_classes;
  head.rows = rows;
  head.cols = cols;
  head.center = plane(center, 0);
  head.corner = plane(corner, 0);
  head.dx = reg[kRegDx];
  head.dy = reg[kRegDy];
  head.z = reg[kRegZ];
  head.length = reg[kRegLength];
  head.width = reg[kRegWidth];
  head.height = reg[kRegHeight];
  head.dir_cos = reg[kRegCos];
  head.dir_sin = reg[kRegSin];
  return head;
}

}  // namespace

HeadOutputs split_head_outputs(rt::Buffer<float> center, rt::Buffer<float> corner,
                               rt::Buffer<float> xy, rt::Buffer<float> z, rt::Buffer<float> dim,
                               rt::Buffer<float> dir, BoxConvention form, int num_classes, int rows,
                               int cols) {
  const bool code = form == BoxConvention::kCode;
  return head_outputs(
      center, corner,
      {plane(xy, 0), plane(xy, 1), plane(z, 0), plane(dim, code ? 1 : 0), plane(dim, code ? 0 : 1),
       plane(dim, 2), plane(dir, code ? 1 : 0), plane(dir, code ? 0 : 1)},
      num_classes, rows, cols);
}

HeadOutputs merge_head_outputs(rt::Buffer<float> center, rt::Buffer<float> reg,
                               rt::Buffer<float> corner, BoxConvention form, int num_classes,
                               int rows, int cols) {
  // Channels of dx, dy, z, l, w, h, cos, sin in the 8-channel regression.
  constexpr std::array<int, kRegCount> kPaper = {0, 1, 2, 3, 4, 5, 6, 7};
  constexpr std::array<int, kRegCount> kCode = {0, 1, 2, 4, 3, 5, 7, 6};
  const auto& channels = form == BoxConvention::kCode ? kCode : kPaper;
  std::array<HeadPlane, kRegCount> planes;
  for (size_t i = 0; i < planes.size(); ++i) planes[i] = plane(reg, channels[i]);
  return head_outputs(center, corner, planes, num_classes, rows, cols);
}

HeadOutputs head_outputs(const Head& head, BoxConvention convention) {
  auto output = [&](const char* name) { return head.output(head.module_index(name)); };
  const int classes = head.out_channels(head.module_index("center_pred"));
  bool merge = false;
  for (int m = 0; m < head.module_count(); ++m) merge |= head.module_name(m) == "reg_pred";
  if (merge)
    return merge_head_outputs(output("center_pred"), output("reg_pred"), output("corner_pred"),
                              convention, classes, head.height(), head.width());
  return split_head_outputs(output("center_pred"), output("corner_pred"), output("xy_pred"),
                            output("z_pred"), output("dim_pred"), output("dir_pred"), convention,
                            classes, head.height(), head.width());
}

KSWarpTunables kswarp_tunables(const rt::DeviceInfo& device) {
  KSWarpTunables tunables;
  if (device.gpu_tunables) {
    // Short strips: more work-items for a GPU (4400 at 400 x 352; untuned, no GPU here).
    tunables.strip_rows = 4;
    tunables.local_x = 32;
  } else {
    // PoCL CPU: long strips amortize the two halo rows (32 rows: 7% less CPU time than 16 at
    // 400 x 352); 8 work-items per group still gives 78 work-groups there.
    tunables.strip_rows = 32;
    tunables.local_x = 8;
  }
  return tunables;
}

KSWarpPeaks::KSWarpPeaks(rt::Context& context, const DecodeParams& config, int num_classes,
                         int rows, int cols, rt::BufferArena& arena, bool plan_confidence,
                         size_t max_candidates)
    : context_(context),
      arena_(arena),
      config_(config),
      num_classes_(num_classes),
      rows_(rows),
      cols_(cols),
      plan_confidence_(plan_confidence),
      tunables_(kswarp_tunables(context.device())) {
  config_.validate();
  if (num_classes < 1 || num_classes > kMaxModelClasses || rows < 2 || cols < 2)
    throw std::invalid_argument("KSWarpPeaks: needs 1 to " + std::to_string(kMaxModelClasses) +
                                " classes (a work-item keeps every class's rows in registers) "
                                "and a map of 2 x 2 or more");
  const size_t map =
      static_cast<size_t>(num_classes) * static_cast<size_t>(rows) * static_cast<size_t>(cols);
  if (map > static_cast<size_t>(INT_MAX) / 16)
    throw std::invalid_argument("KSWarpPeaks: map too large for 32-bit offsets");
  capacity_ = max_candidates > 0 ? std::min(max_candidates, map) : map;
  strips_ = (rows + tunables_.strip_rows - 1) / tunables_.strip_rows;

  records_ = arena.plan<Candidate>("kswarp_candidates", capacity_);
  count_ = arena.plan<int32_t>("kswarp_candidate_count", 1);
  confidence_ = arena.plan<float>("kswarp_confidence", plan_confidence ? map : 0);

  rt::BuildOptions options;
  options.define("KSWARP_FORM", kernel_form(config_.kswarp))
      .define("HEADING_FROM_ROTATION_Y", config_.box_convention == BoxConvention::kCode ? 1 : 0)
      .define("STRIP_ROWS", tunables_.strip_rows)
      .define("NUM_CLASSES", num_classes);
  // Same bits for the same pixel from every work-item and the host reference: IEEE divide and
  // sqrt where the device offers them (PoCL does; OpenCL's default allows 2.5 / 3 ulp).
  const auto fp_config = context.device().device.getInfo<CL_DEVICE_SINGLE_FP_CONFIG>();
  if (fp_config & CL_FP_CORRECTLY_ROUNDED_DIVIDE_SQRT)
    options.flag("-cl-fp32-correctly-rounded-divide-sqrt");
  kernel_ = context.kernel("kswarp_peaks.cl", "kswarp_peaks", options);
}

void KSWarpPeaks::set_threshold(float threshold) {
  DecodeParams next = config_;
  next.score_threshold = threshold;
  next.validate();
  config_ = next;
}

void KSWarpPeaks::set_top_k(int top_k) {
  DecodeParams next = config_;
  next.top_k = top_k;
  next.validate();
  config_ = next;
}

rt::Buffer<float> KSWarpPeaks::confidence() const {
  if (!plan_confidence_)
    throw std::logic_error("KSWarpPeaks::confidence: built without plan_confidence");
  return arena_.get(confidence_);
}

void KSWarpPeaks::check_head(const HeadOutputs& head) const {
  if (head.num_classes != num_classes_ || head.rows != rows_ || head.cols != cols_)
    throw std::invalid_argument("KSWarpPeaks: head outputs are " +
                                std::to_string(head.num_classes) + " x " +
                                std::to_string(head.rows) + " x " + std::to_string(head.cols) +
                                ", the op was built for " + std::to_string(num_classes_) + " x " +
                                std::to_string(rows_) + " x " + std::to_string(cols_));
  const size_t plane_size = static_cast<size_t>(rows_) * static_cast<size_t>(cols_);
  auto check = [&](const HeadPlane& p, int channels, const char* name) {
    if (p.channel < 0 ||
        p.buffer.size() <
            (static_cast<size_t>(p.channel) + static_cast<size_t>(channels)) * plane_size)
      throw std::invalid_argument(std::string("KSWarpPeaks: head output '") + name + "' (channel " +
                                  std::to_string(p.channel) + ") does not fit its " +
                                  std::to_string(p.buffer.size()) + "-float buffer");
  };
  check(head.center, num_classes_, "center");
  if (config_.kswarp != KsWarpForm::kOff) check(head.corner, num_classes_, "corner");
  check(head.dx, 1, "dx");
  check(head.dy, 1, "dy");
  check(head.z, 1, "z");
  check(head.length, 1, "length");
  check(head.width, 1, "width");
  check(head.height, 1, "height");
  check(head.dir_cos, 1, "dir_cos");
  check(head.dir_sin, 1, "dir_sin");
}

void KSWarpPeaks::enqueue(const HeadOutputs& head, bool write_confidence) {
  check_head(head);
  if (write_confidence && !plan_confidence_)
    throw std::logic_error("KSWarpPeaks::enqueue: write_confidence without plan_confidence");
  auto records = arena_.get(records_);
  auto count = arena_.get(count_);
  auto confidence = arena_.get(confidence_);
  count.fill(context_.queue(), 0);

  const int plane_size = rows_ * cols_;
  // The off form reads no corner heatmap: any valid buffer stands in for the argument.
  const HeadPlane& corner = config_.kswarp == KsWarpForm::kOff ? head.center : head.corner;
  cl_uint arg = 0;
  auto set_plane = [&](const HeadPlane& p, const char* name) {
    rt::check(kernel_.setArg(arg++, p.buffer.cl()), name);
    rt::check(kernel_.setArg(arg++, static_cast<cl_int>(p.channel * plane_size)), name);
  };
  set_plane(head.center, "clSetKernelArg(center)");
  set_plane(corner, "clSetKernelArg(corner)");
  set_plane(head.dx, "clSetKernelArg(dx)");
  set_plane(head.dy, "clSetKernelArg(dy)");
  set_plane(head.z, "clSetKernelArg(z)");
  set_plane(head.length, "clSetKernelArg(length)");
  set_plane(head.width, "clSetKernelArg(width)");
  set_plane(head.height, "clSetKernelArg(height)");
  set_plane(head.dir_cos, "clSetKernelArg(dir_cos)");
  set_plane(head.dir_sin, "clSetKernelArg(dir_sin)");
  auto set = [&](const auto& value, const char* name) {
    rt::check(kernel_.setArg(arg++, value), name);
  };
  set(static_cast<cl_int>(rows_), "clSetKernelArg(H)");
  set(static_cast<cl_int>(cols_), "clSetKernelArg(W)");
  set(static_cast<cl_float>(1.0f / config_.cell_x), "clSetKernelArg(inv_cell_x)");
  set(static_cast<cl_float>(1.0f / config_.cell_y), "clSetKernelArg(inv_cell_y)");
  set(static_cast<cl_float>(config_.score_threshold), "clSetKernelArg(threshold)");
  set(static_cast<cl_int>(write_confidence ? 1 : 0), "clSetKernelArg(write_confidence)");
  set(confidence.cl(), "clSetKernelArg(conf_out)");
  set(records.cl(), "clSetKernelArg(records)");
  set(count.cl(), "clSetKernelArg(count)");
  set(static_cast<cl_int>(capacity_), "clSetKernelArg(capacity)");

  constexpr int kOutCols = 8;  // OUT_COLS of kernels/kswarp_peaks.cl
  const size_t blocks = static_cast<size_t>((cols_ + kOutCols - 1) / kOutCols);
  const size_t global_x = round_up(blocks, tunables_.local_x);
  const size_t global_y = static_cast<size_t>(strips_);
  context_.enqueue(kernel_, "kswarp_peaks", cl::NDRange(global_x, global_y),
                   cl::NDRange(tunables_.local_x, 1));
}

std::vector<Candidate> KSWarpPeaks::collect() {
  auto records = arena_.get(records_);
  auto count = arena_.get(count_);
  int32_t found = 0;
  count.read(context_.queue(), std::span<int32_t>(&found, 1));
  if (found < 0 || static_cast<size_t>(found) > capacity_)
    throw std::runtime_error("KSWarpPeaks: " + std::to_string(found) +
                             " candidates found, more than the list's capacity of " +
                             std::to_string(capacity_) +
                             " (raise max_candidates or the threshold)");
  last_count_ = static_cast<size_t>(found);
  std::vector<Candidate> candidates(last_count_);
  records.read(context_.queue(), std::span<Candidate>(candidates));
  keep_top_k(candidates, config_.top_k);
  return candidates;
}

}  // namespace cn3d
