// Fused KSWarp + 3x3 max-pool + peak extraction on the device, top-K on the host (spec §5).
//
// Use: build once per model (plans its buffers in the arena, builds the kernel for the KSWarp
// form), then per frame enqueue() the head outputs and collect() the top-K candidates, each with
// the raw box regression of its pixel; host/decode/boxes.h turns them into boxes.
#pragma once

#include <cstddef>
#include <vector>

#include "host/decode/candidate.h"
#include "host/decode/decode_params.h"
#include "runtime/arena.h"
#include "runtime/buffer.h"
#include "runtime/context.h"

namespace cn3d {

// One quantity of the head's output: a planar [channels][rows][cols] device buffer and the
// channel that holds it (for the heatmaps: the channel of class 0, classes following).
struct HeadPlane {
  rt::Buffer<float> buffer;
  int channel = 0;
};

// Where the decoder finds each head output (after activations, spec §4), whatever the head
// variant: the Split head's six buffers and the Merge head's three both map onto it, and so do
// the paper's and the code's channel orders. Build it with the functions below.
struct HeadOutputs {
  int num_classes = 1;
  int rows = 0;      // output map height (400 for KITTI)
  int cols = 0;      // output map width (352)
  HeadPlane center;  // class heatmaps, sigmoid
  HeadPlane corner;  // corner heatmaps, sigmoid; unused by KsWarpForm::kOff (may be empty then)
  HeadPlane dx, dy;  // sub-pixel offsets along col and row, sigmoid
  HeadPlane z;
  HeadPlane length, width, height;  // metres; length along the heading
  HeadPlane dir_cos, dir_sin;       // tanh
};

// Split head (spec §4): center [C], corner [C], xy [2] (dx, dy), z [1], dim [3], dir [2]. The
// regression form gives the channel order of dim ((l, w, h) paper, (w, l, h) code) and of dir
// ((cos, sin) paper, (sin, cos) code).
HeadOutputs split_head_outputs(rt::Buffer<float> center, rt::Buffer<float> corner,
                               rt::Buffer<float> xy, rt::Buffer<float> z, rt::Buffer<float> dim,
                               rt::Buffer<float> dir, BoxConvention form, int num_classes, int rows,
                               int cols);

// Merge head (spec §4): center [C], reg [8] = (dx, dy, z, l, w, h, cos, sin) for the paper form
// ((dx, dy, z, w, l, h, sin, cos) for the code form's orders), corner [C].
HeadOutputs merge_head_outputs(rt::Buffer<float> center, rt::Buffer<float> reg,
                               rt::Buffer<float> corner, BoxConvention form, int num_classes,
                               int rows, int cols);

class Head;  // host/ops/head.h

// The outputs of the head op by module name: Split (center_pred, xy_pred, z_pred, dim_pred,
// dir_pred, corner_pred) or Merge (center_pred, reg_pred, corner_pred), channel orders of the
// box convention. The buffers are the head's own (no copy).
HeadOutputs head_outputs(const Head& head, BoxConvention convention);

// Compile-time tunables of the kernel, by device type.
struct KSWarpTunables {
  int strip_rows = 16;  // output rows per work-item
  size_t local_x = 8;   // work-group size along the column blocks (work-groups are local_x x 1)
};
KSWarpTunables kswarp_tunables(const rt::DeviceInfo& device);

class KSWarpPeaks {
 public:
  // Plans its buffers in `arena` (the owner allocates): the candidate list (num_classes · rows ·
  // cols records unless max_candidates > 0 caps it; a flat map can make every pixel a peak), its
  // counter and, with plan_confidence, the [C][rows][cols] confidence map for --dump.
  KSWarpPeaks(rt::Context& context, const DecodeParams& config, int num_classes, int rows, int cols,
              rt::BufferArena& arena, bool plan_confidence = false, size_t max_candidates = 0);

  // Enqueues the counter reset and the fused kernel. With write_confidence (needs
  // plan_confidence) the kernel also writes the confidence map to confidence().
  void enqueue(const HeadOutputs& head, bool write_confidence = false);

  // Waits for the kernel, reads the candidates back and returns the top_k of them in the
  // deterministic order (score descending, then class, row, col ascending). More candidates than
  // the list holds: std::runtime_error (only possible with a max_candidates cap).
  std::vector<Candidate> collect();

  std::vector<Candidate> run(const HeadOutputs& head, bool write_confidence = false) {
    enqueue(head, write_confidence);
    return collect();
  }

  // Threshold and K may change between frames (the command line overrides the model config).
  void set_threshold(float threshold);
  void set_top_k(int top_k);
  const DecodeParams& config() const { return config_; }

  // The confidence map of the last enqueue(..., true): [C][rows][cols] float.
  rt::Buffer<float> confidence() const;
  // Candidates (local maxima above the threshold) the last collect() found, before top-K.
  size_t last_candidate_count() const { return last_count_; }
  size_t capacity() const { return capacity_; }

 private:
  void check_head(const HeadOutputs& head) const;

  rt::Context& context_;
  rt::BufferArena& arena_;
  DecodeParams config_;
  int num_classes_;
  int rows_;
  int cols_;
  bool plan_confidence_;
  size_t capacity_;
  KSWarpTunables tunables_;
  int strips_;
  cl::Kernel kernel_;
  rt::BufferId<Candidate> records_;
  rt::BufferId<int32_t> count_;
  rt::BufferId<float> confidence_;
  size_t last_count_ = 0;
};

}  // namespace cn3d
