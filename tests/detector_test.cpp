// End-to-end tests of the Detector (issue 6): the whole network on random-weight models, each
// stage of the --dump checked against the plain C++ references (tests/reference) applied to the
// PREVIOUS dumped stage, so every comparison isolates one stage; determinism; the full-size
// KITTI Car config on a real frame; no device allocation in the steady state.
//
// Tolerances (|device - reference| <= abs + rel * |reference|), from the per-op tests, scaled
// by the depth of the stage where the reference chains several ops on its own:
//   voxel features: abs 0, rel 3e-7 (voxelize_test: the division is the only difference);
//     coordinates, counts and statistics exact.
//   bev: the 14 sparse layers chained in the reference from the dumped voxel features (the
//     dump has no per-layer outputs): 14 x the per-layer tolerance of sparse_encoder_test
//     (1e-4 * rms + 1e-4 * |e|): abs 1.4e-3 * rms(bev), rel 1.4e-3. The site sets are
//     recomputed from the coordinates alone (no rulebook); zero cells must be exact zeros.
//   backbone: 4 convs + offset conv + DCNv2 + transposed conv chained from the dumped bev:
//     7 x the loosest per-op tolerance among them (DCNv2's 1e-4 + 1e-4; conv2d 2e-5, conv
//     transpose 1e-5), taken relative to the stage's rms as in the sparse test (the per-op
//     tests use O(1) data): abs 7e-4 * rms(backbone), rel 7e-4.
//   head outputs: one stage (head_test: 3e-5 + 3e-5 on O(1) inputs); the float sums' error
//     scales with the input's magnitude, so abs 3e-5 * max(1, rms(backbone)), rel 3e-5.
//   confidence: kswarp_peaks_test: paper form abs 3e-6 (double vs float sums of values <= 1),
//     code and off forms exact (same float operations in the same order).
//   boxes: exact: the reference peaks of the dumped confidence with the dumped maps' regression,
//     decoded by host/decode decode_boxes, must equal the detector's boxes bit for bit.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <iostream>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "host/decode/boxes.h"
#include "host/decode/decode_params.h"
#include "host/io/point_cloud.h"
#include "host/model/model_config.h"
#include "host/model/model_file.h"
#include "host/network/detector.h"
#include "host/network/network.h"
#include "host/ops/batch_norm.h"
#include "host/ops/conv2d.h"
#include "host/ops/conv_transpose2d.h"
#include "host/ops/head.h"
#include "host/synth/scene.h"
#include "host/voxel/voxel_grid.h"
#include "tests/reference/conv2d.h"
#include "tests/reference/conv_transpose2d.h"
#include "tests/reference/deform_conv2d.h"
#include "tests/reference/head.h"
#include "tests/reference/kswarp_peaks.h"
#include "tests/reference/sparse_conv.h"
#include "tests/reference/voxelize.h"
#include "tests/support/cl_environment.h"
#include "tests/support/compare.h"
#include "tests/support/models_dir.h"
#include "tests/support/shared_data.h"

namespace cn3d {
namespace {

constexpr test::Tolerance kVoxelFeatures{0.0, 3.0e-7};
constexpr double kSparseLayers = 14.0, kSparsePerLayer = 1e-4;
constexpr double kBackboneOps = 7.0, kBackbonePerOp = 1e-4;
constexpr test::Tolerance kHead{3e-5, 3e-5};
constexpr test::Tolerance kPaperConfidence{3.0e-6, 0.0};
constexpr test::Tolerance kExact{0.0, 0.0};

using Dump = std::vector<DumpTensor>;

const DumpTensor& find(const Dump& dump, const std::string& name) {
  for (const auto& t : dump)
    if (t.name == name) return t;
  throw std::runtime_error("dump has no tensor " + name);
}

bool has(const Dump& dump, const std::string& name) {
  return std::any_of(dump.begin(), dump.end(), [&](const DumpTensor& t) { return t.name == name; });
}

double rms(const std::vector<float>& v) {
  double sum = 0.0;
  for (float x : v) sum += static_cast<double>(x) * x;
  return std::sqrt(sum / static_cast<double>(std::max<size_t>(1, v.size())));
}

double max_abs_diff(const std::vector<float>& a, const std::vector<float>& b) {
  double worst = 0.0;
  for (size_t i = 0; i < std::min(a.size(), b.size()); ++i)
    worst = std::max(worst, std::abs(static_cast<double>(a[i]) - b[i]));
  return worst;
}

// Prints one stage's measurement and checks it.
void expect_stage(const std::string& label, const std::string& stage,
                  const std::vector<float>& actual, const std::vector<float>& expected,
                  test::Tolerance tol) {
  std::cout << "[ " << label << " ] " << stage << ": " << expected.size() << " values, rms "
            << rms(expected) << ", max |device - reference| " << max_abs_diff(actual, expected)
            << " (tolerance abs " << tol.abs << " + rel " << tol.rel << ")" << std::endl;
  EXPECT_TRUE(test::all_near(actual, expected, tol)) << stage;
}

std::vector<float> tensor(const Model& model, const std::string& name) {
  const auto values = model.tensor(name);
  return {values.begin(), values.end()};
}

std::vector<int64_t> chw(int c, int64_t h, int64_t w) { return {c, h, w}; }

// ---- Stage references.

// Voxel features and coordinates against ref::voxelize of the cloud.
void check_voxels(const std::string& label, const Model& model, const PointCloud& cloud,
                  const Dump& dump, const Detection& detection) {
  const VoxelGridConfig& grid = model.config().voxel;
  const ref::Voxels expected = ref::voxelize(cloud, grid);
  const size_t n = expected.coords.size();
  ASSERT_EQ(static_cast<size_t>(detection.num_voxels), n);
  EXPECT_EQ(detection.voxelization.out_of_range, expected.out_of_range);
  EXPECT_EQ(detection.voxelization.voxel_full, expected.voxel_full);
  EXPECT_EQ(detection.voxelization.dropped_at_voxel_cap, expected.dropped_at_voxel_cap);
  const auto& features = find(dump, "voxel_features");
  const auto& coords = find(dump, "voxel_coords");
  const int64_t f = grid.num_point_features;
  EXPECT_EQ(features.shape, (std::vector<int64_t>{static_cast<int64_t>(n), f}));
  EXPECT_EQ(coords.shape, (std::vector<int64_t>{static_cast<int64_t>(n), 4}));
  std::vector<float> expected_features, expected_coords;
  for (size_t v = 0; v < n; ++v) {
    expected_features.insert(expected_features.end(), expected.mean_features[v].begin(),
                             expected.mean_features[v].end());
    for (int32_t c : expected.coords[v]) expected_coords.push_back(static_cast<float>(c));
  }
  EXPECT_EQ(coords.values, expected_coords) << "voxel coordinates or order differ";
  expect_stage(label, "voxel_features", features.values, expected_features, kVoxelFeatures);
}

// The output sites of a strided sparse conv from the input coordinates alone: every output o
// with o * s - p + k = i for an input i and a kernel offset 0 <= k < kernel, inside the output
// grid, per axis.
sparse::SiteSet strided_sites(const sparse::SiteSet& in, const sparse::ConvGeometry& g) {
  sparse::SiteSet out;
  out.grid = g.output_grid(in.grid);
  const int extent[3] = {out.grid.depth, out.grid.height, out.grid.width};
  std::set<std::array<int32_t, 4>> sites;
  for (int i = 0; i < in.size(); ++i) {
    const int32_t* c = &in.coords[static_cast<size_t>(i) * 4];
    std::vector<int32_t> axis[3];
    for (int a = 0; a < 3; ++a)
      for (int k = 0; k < g.kernel[a]; ++k) {
        const int num = c[a + 1] + g.padding[a] - k;
        if (num >= 0 && num % g.stride[a] == 0 && num / g.stride[a] < extent[a])
          axis[a].push_back(num / g.stride[a]);
      }
    for (int32_t z : axis[0])
      for (int32_t y : axis[1])
        for (int32_t x : axis[2]) sites.insert({c[0], z, y, x});
  }
  for (const auto& s : sites) out.coords.insert(out.coords.end(), s.begin(), s.end());
  return out;
}

// bev against the 14 reference sparse layers run on the dumped voxel features and coordinates.
void check_bev(const std::string& label, const Model& model, const Dump& dump) {
  const Topology& topology = model.topology();
  const auto& features = find(dump, "voxel_features");
  const auto& coords = find(dump, "voxel_coords");
  sparse::SiteSet sites;
  sites.grid = {1, static_cast<int>(topology.grid_dhw[0]), static_cast<int>(topology.grid_dhw[1]),
                static_cast<int>(topology.grid_dhw[2])};
  for (float c : coords.values) sites.coords.push_back(static_cast<int32_t>(c));
  std::vector<float> x = features.values;
  int stride = model.config().voxel.num_point_features;
  for (const SparseConvLayer& layer : topology.encoder) {
    const bool submanifold = layer.kind == SparseConvKind::kSubmanifold;
    const sparse::ConvGeometry geometry{layer.kernel, layer.stride, layer.padding};
    const sparse::SiteSet out = submanifold ? sites : strided_sites(sites, geometry);
    x = ref::sparse_conv(sites, x, stride, layer.in_channels, out, geometry, submanifold,
                         tensor(model, layer.prefix + ".weight"), layer.out_channels,
                         model.batch_norm(layer.bn_prefix),
                         model.config().network.leaky_relu_slope);
    stride = layer.out_channels;
    sites = out;
  }
  const auto expected = ref::sparse_to_bev(sites, x, stride, stride);
  const auto& bev = find(dump, "bev");
  EXPECT_EQ(bev.shape, chw(topology.bev_channels, topology.bev_height, topology.bev_width));
  ASSERT_EQ(bev.values.size(), expected.size());
  // Cells without a site are exact zeros on both sides.
  size_t zero_mismatch = 0;
  for (size_t i = 0; i < expected.size(); ++i)
    if ((expected[i] == 0.0f) != (bev.values[i] == 0.0f)) ++zero_mismatch;
  EXPECT_EQ(zero_mismatch, 0u) << "bev occupancy differs";
  std::cout << "[ " << label << " ] encoder output sites: " << sites.size() << std::endl;
  const double r = rms(expected);
  EXPECT_GT(r, 1e-3) << "activations vanished: the test would prove little";
  expect_stage(label, "bev", bev.values, expected,
               {kSparseLayers * kSparsePerLayer * r, kSparseLayers * kSparsePerLayer});
}

Conv2dParams conv2d_params(const Model& model, const Conv2dLayer& layer) {
  Conv2dParams p;
  p.in_channels = layer.in_channels;
  p.out_channels = layer.out_channels;
  p.kernel_size = layer.kernel;
  p.weight = tensor(model, layer.prefix + ".weight");
  if (layer.bias) p.bias = tensor(model, layer.prefix + ".bias");
  if (!layer.bn_prefix.empty()) p.batch_norm = model.batch_norm(layer.bn_prefix);
  p.leaky_relu = layer.leaky_relu;
  return p;
}

// backbone (= head input) against the reference 2D backbone on the dumped bev.
void check_backbone(const std::string& label, const Model& model, const Dump& dump) {
  const Topology& t = model.topology();
  const int rows = static_cast<int>(t.bev_height), cols = static_cast<int>(t.bev_width);
  std::vector<float> x = find(dump, "bev").values;
  for (const auto& layer : t.backbone_blocks)
    x = reference::conv2d(x, rows, cols, conv2d_params(model, layer));
  const auto offset_mask =
      reference::conv2d(x, rows, cols, conv2d_params(model, t.offset_mask_conv));
  const int b = t.dcn.out_channels;
  auto dcn = ref::deform_conv2d_3x3(x, {t.dcn.in_channels, rows, cols}, offset_mask,
                                    tensor(model, t.dcn.prefix + ".weight"), b,
                                    tensor(model, t.dcn.prefix + ".bias"));
  const ChannelAffine bn = fold_batch_norm(model.batch_norm(t.dcn.bn_prefix));
  ref::affine_leaky_relu(dcn, {b, rows, cols}, bn.scale, bn.shift, true,
                         model.config().network.leaky_relu_slope);
  ConvTranspose2dParams deconv;
  deconv.in_channels = t.deconv.in_channels;
  deconv.out_channels = t.deconv.out_channels;
  deconv.weight = tensor(model, t.deconv.prefix + ".weight");
  deconv.batch_norm = model.batch_norm(t.deconv.bn_prefix);
  deconv.leaky_relu = true;
  const auto expected = reference::conv_transpose2d(dcn, rows, cols, deconv);
  const auto& backbone = find(dump, "backbone");
  EXPECT_EQ(backbone.shape, chw(t.deconv.out_channels, t.head_height, t.head_width));
  const double r = rms(expected);
  EXPECT_GT(r, 1e-3) << "activations vanished: the test would prove little";
  expect_stage(label, "backbone", backbone.values, expected,
               {kBackboneOps * kBackbonePerOp * r, kBackboneOps * kBackbonePerOp});
}

std::string dump_name(const std::string& module) {
  return module.substr(0, module.size() - std::string("_pred").size());
}

// Every head output against the reference head module on the dumped backbone.
void check_head(const std::string& label, const Model& model, const Dump& dump) {
  const Topology& t = model.topology();
  const int rows = static_cast<int>(t.head_height), cols = static_cast<int>(t.head_width);
  const auto& input = find(dump, "backbone").values;
  const double scale = std::max(1.0, rms(input));
  for (const HeadModule& module : t.head) {
    HeadModuleParams p = head_module_params(module, t.head_in_channels, t.head_channels);
    const std::string prefix = "bbox_head." + module.name;
    p.hidden_weight = tensor(model, prefix + ".0.weight");
    p.hidden_bias = tensor(model, prefix + ".0.bias");
    p.out_weight = tensor(model, prefix + ".2.weight");
    p.out_bias = tensor(model, prefix + ".2.bias");
    const auto& actual = find(dump, dump_name(module.name));
    EXPECT_EQ(actual.shape, chw(module.out_channels, rows, cols));
    expect_stage(label, actual.name, actual.values, reference::head_module(input, rows, cols, p),
                 {kHead.abs * scale, kHead.rel});
  }
}

// The dumped head maps by meaning (the channel orders of spec §4 for each variant and form).
ref::HostHead host_head(const ModelConfig& config, const Topology& t, const Dump& dump) {
  ref::HostHead h;
  h.num_classes = config.num_classes();
  h.rows = static_cast<int>(t.head_height);
  h.cols = static_cast<int>(t.head_width);
  const size_t plane = static_cast<size_t>(h.rows) * static_cast<size_t>(h.cols);
  const auto channel = [&](const std::string& name, size_t c) {
    const auto& v = find(dump, name).values;
    return std::vector<float>(v.begin() + static_cast<long>(c * plane),
                              v.begin() + static_cast<long>((c + 1) * plane));
  };
  h.center = find(dump, "center").values;
  h.corner = find(dump, "corner").values;
  const bool code = config.decode.box_convention == BoxConvention::kCode;
  std::vector<float>* dims[3] = {code ? &h.width : &h.length, code ? &h.length : &h.width,
                                 &h.height};
  std::vector<float>* dirs[2] = {code ? &h.dir_sin : &h.dir_cos, code ? &h.dir_cos : &h.dir_sin};
  if (config.network.head == HeadVariant::kSplit) {
    h.dx = channel("xy", 0);
    h.dy = channel("xy", 1);
    h.z = channel("z", 0);
    for (size_t c = 0; c < 3; ++c) *dims[c] = channel("dim", c);
    for (size_t c = 0; c < 2; ++c) *dirs[c] = channel("dir", c);
  } else {
    h.dx = channel("reg", 0);
    h.dy = channel("reg", 1);
    h.z = channel("reg", 2);
    for (size_t c = 0; c < 3; ++c) *dims[c] = channel("reg", 3 + c);
    for (size_t c = 0; c < 2; ++c) *dirs[c] = channel("reg", 6 + c);
  }
  return h;
}

bool same_box(const Box& a, const Box& b) {
  const auto bits = [](float v) {
    uint32_t u;
    std::memcpy(&u, &v, sizeof u);
    return u;
  };
  const float fa[] = {a.score, a.x, a.y, a.z, a.l, a.w, a.h, a.yaw, a.velocity[0], a.velocity[1]};
  const float fb[] = {b.score, b.x, b.y, b.z, b.l, b.w, b.h, b.yaw, b.velocity[0], b.velocity[1]};
  for (size_t i = 0; i < std::size(fa); ++i)
    if (bits(fa[i]) != bits(fb[i])) return false;
  return a.cls == b.cls && a.has_velocity == b.has_velocity;
}

::testing::AssertionResult same_boxes(const std::vector<Box>& actual,
                                      const std::vector<Box>& expected) {
  if (actual.size() != expected.size())
    return ::testing::AssertionFailure() << actual.size() << " boxes, expected " << expected.size();
  for (size_t i = 0; i < actual.size(); ++i)
    if (!same_box(actual[i], expected[i]))
      return ::testing::AssertionFailure()
             << "box " << i << ": class " << actual[i].cls << " score " << actual[i].score
             << " at (" << actual[i].x << ", " << actual[i].y << ", " << actual[i].z << ") yaw "
             << actual[i].yaw << ", expected class " << expected[i].cls << " score "
             << expected[i].score << " at (" << expected[i].x << ", " << expected[i].y << ", "
             << expected[i].z << ") yaw " << expected[i].yaw;
  return ::testing::AssertionSuccess();
}

// confidence against the reference KSWarp on the dumped head maps; boxes against the reference
// peaks of the dumped confidence, decoded.
void check_decode(const std::string& label, const Model& model, const Dump& dump,
                  const Detection& detection) {
  const ModelConfig& config = model.config();
  const Topology& t = model.topology();
  const DecodeParams params = decode_params(config);
  const ref::HostHead head = host_head(config, t, dump);
  const auto& confidence = find(dump, "confidence");
  EXPECT_EQ(confidence.shape, chw(config.num_classes(), t.head_height, t.head_width));
  const auto expected_conf = ref::kswarp_confidence(head, params.kswarp, params.box_convention,
                                                    1.0f / params.cell_x, 1.0f / params.cell_y);
  expect_stage(label, "confidence", confidence.values, expected_conf,
               params.kswarp == KsWarpForm::kPaper ? kPaperConfidence : kExact);

  const auto all = ref::peaks(confidence.values, head, params.score_threshold, 1 << 30);
  EXPECT_EQ(detection.candidates, all.size());
  auto candidates = all;
  if (candidates.size() > static_cast<size_t>(params.top_k))
    candidates.resize(static_cast<size_t>(params.top_k));
  auto expected = decode_boxes(candidates, params);
  if (config.network.velocity) {
    const bool split = config.network.head == HeadVariant::kSplit;
    const auto& vel = find(dump, split ? "vel" : "reg").values;
    const size_t first = split ? 0 : 8;
    const size_t plane = static_cast<size_t>(t.head_height) * static_cast<size_t>(t.head_width);
    for (size_t i = 0; i < candidates.size(); ++i) {
      const size_t pixel =
          static_cast<size_t>(candidates[i].row) * static_cast<size_t>(t.head_width) +
          static_cast<size_t>(candidates[i].col);
      expected[i].has_velocity = true;
      expected[i].velocity = {vel[first * plane + pixel], vel[(first + 1) * plane + pixel]};
    }
  }
  std::cout << "[ " << label << " ] " << all.size() << " candidates, " << detection.boxes.size()
            << " boxes" << std::endl;
  EXPECT_GT(detection.boxes.size(), 0u) << "no boxes: the decode check would prove little";
  EXPECT_TRUE(same_boxes(detection.boxes, expected));
}

DetectorOptions dump_options() {
  DetectorOptions options;
  options.enable_dump = true;
  return options;
}

// Runs one frame through a fresh dump-enabled Detector and checks every stage.
void check_chain(const std::string& label, const Model& model, const PointCloud& cloud) {
  SCOPED_TRACE(label);
  const auto start = std::chrono::steady_clock::now();
  Detector detector(model, dump_options());
  Dump dump;
  const Detection detection = detector.detect(cloud, &dump);
  const auto ran = std::chrono::steady_clock::now();
  std::cout << "[ " << label << " ] " << cloud.size() << " points, " << detection.num_voxels
            << " voxels, detector " << std::chrono::duration<double>(ran - start).count()
            << " s (construction included)" << std::endl;
  ASSERT_GT(detection.num_voxels, 0);
  check_voxels(label, model, cloud, dump, detection);
  check_bev(label, model, dump);
  check_backbone(label, model, dump);
  check_head(label, model, dump);
  check_decode(label, model, dump, detection);
  std::cout << "[ " << label << " ] references "
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - ran).count() << " s"
            << std::endl;
}

// ---- Models and inputs.

ModelConfig tiny_config() { return load_model_config(test::models_dir() / "tiny-test.json"); }

// The Merge head with the training code's KSWarp and box convention.
ModelConfig tiny_merge_code_config() {
  ModelConfig config = tiny_config();
  config.name = "tiny-test-merge-code";
  config.network.head = HeadVariant::kMerge;
  config.decode.kswarp = KsWarpForm::kCode;
  config.decode.box_convention = BoxConvention::kCode;
  config.validate();
  return config;
}

// Split head with velocity, KSWarp off (confidence = the center heatmap).
ModelConfig tiny_velocity_config() {
  ModelConfig config = tiny_config();
  config.name = "tiny-test-velocity";
  config.network.velocity = true;
  config.decode.kswarp = KsWarpForm::kOff;
  config.validate();
  return config;
}

PointCloud synthetic_cloud(uint64_t seed = 3) {
  SceneOptions options;
  options.seed = seed;
  return make_synthetic_scene(options).points;
}

PointCloud kitti_cloud() {
  return read_point_file(test::kitti_dir() / "velodyne_reduced" /
                         (test::kitti_frames()[0] + ".bin"));
}

bool same_dump(const Dump& a, const Dump& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (a[i].name != b[i].name || a[i].shape != b[i].shape ||
        a[i].values.size() != b[i].values.size() ||
        std::memcmp(a[i].values.data(), b[i].values.data(), a[i].values.size() * sizeof(float)) !=
            0)
      return false;
  return true;
}

// ---- Tests.

TEST(Detector, DumpNamesAndShapes) {
  for (const ModelConfig& config :
       {tiny_config(), tiny_merge_code_config(), tiny_velocity_config()}) {
    SCOPED_TRACE(config.name);
    const Model model(config, random_model_weights(config, 11));
    Detector detector(model, dump_options());
    Dump dump;
    detector.detect(synthetic_cloud(), &dump);
    std::vector<std::string> names;
    for (const auto& t : dump) names.push_back(t.name);
    std::vector<std::string> expected = {"voxel_features", "voxel_coords", "bev", "backbone"};
    for (const auto& m : model.topology().head) expected.push_back(dump_name(m.name));
    expected.push_back("confidence");
    EXPECT_EQ(names, expected);
    EXPECT_EQ(has(dump, "vel"),
              config.network.velocity && config.network.head == HeadVariant::kSplit);
    for (const auto& t : dump) {
      int64_t count = 1;
      for (int64_t d : t.shape) count *= d;
      EXPECT_EQ(static_cast<size_t>(count), t.values.size()) << t.name;
    }
  }
}

TEST(Detector, SyntheticSceneMatchesChainedReferences) {
  const ModelConfig config = tiny_config();
  check_chain("split/paper synthetic", Model(config, random_model_weights(config, 1)),
              synthetic_cloud());
}

TEST(Detector, MergeHeadCodeFormMatchesChainedReferences) {
  const ModelConfig config = tiny_merge_code_config();
  check_chain("merge/code synthetic", Model(config, random_model_weights(config, 2)),
              synthetic_cloud());
}

TEST(Detector, VelocityModelMatchesChainedReferences) {
  const ModelConfig config = tiny_velocity_config();
  check_chain("split/velocity/off synthetic", Model(config, random_model_weights(config, 3)),
              synthetic_cloud(5));
}

TEST(Detector, RealKittiFrameMatchesChainedReferences) {
  CN3D_REQUIRE_KITTI();
  const ModelConfig config = tiny_config();
  check_chain("split/paper kitti " + test::kitti_frames()[0],
              Model(config, random_model_weights(config, 4)), kitti_cloud());
}

TEST(Detector, DeterministicAcrossRunsAndDetectors) {
  const ModelConfig config = tiny_merge_code_config();
  const Model model(config, random_model_weights(config, 6));
  const PointCloud cloud = synthetic_cloud();
  Detector first(model, dump_options());
  Detector second(model, dump_options());
  Dump a, b, c;
  const Detection da = first.detect(cloud, &a);
  const Detection db = first.detect(cloud, &b);
  const Detection dc = second.detect(cloud, &c);
  ASSERT_GT(da.boxes.size(), 0u);
  EXPECT_TRUE(same_boxes(db.boxes, da.boxes)) << "same Detector, second run";
  EXPECT_TRUE(same_boxes(dc.boxes, da.boxes)) << "second Detector";
  EXPECT_TRUE(same_dump(b, a)) << "same Detector, second run";
  EXPECT_TRUE(same_dump(c, a)) << "second Detector";
  // A dump does not change the result.
  EXPECT_TRUE(same_boxes(first.detect(cloud).boxes, da.boxes));
}

// The memory plan (shared buffers, head row strips, the head's fused 1x1s) changes where
// values live, never what they are: boxes and every dumped tensor bit-identical to the plan without
// sharing, and a frame after a different frame too (nothing of it survives in a shared buffer).
TEST(Detector, MemoryPlanDoesNotChangeResults) {
  for (const ModelConfig& config : {tiny_config(), tiny_velocity_config()}) {
    SCOPED_TRACE(config.name);
    const Model model(config, random_model_weights(config, 12));
    const PointCloud cloud = synthetic_cloud();
    DetectorOptions unshared = dump_options();
    unshared.memory = {.share = false, .head_strip_rows = INT_MAX, .fuse_head_epilogue = false};
    Detector baseline(model, unshared);
    Dump expected;
    const Detection want = baseline.detect(cloud, &expected);
    ASSERT_GT(want.boxes.size(), 0u);
    const DeviceMemory baseline_memory = baseline.device_memory();
    EXPECT_EQ(baseline_memory.activations, baseline_memory.activations_unshared);
    // Without a dump the ops' results share memory too (with one they live to the frame's end).
    Detector plain(model);
    EXPECT_TRUE(same_boxes(plain.detect(cloud).boxes, want.boxes)) << "no dump";
    plain.detect(synthetic_cloud(9));
    EXPECT_TRUE(same_boxes(plain.detect(cloud).boxes, want.boxes)) << "no dump, another frame";
    for (const MemoryPlan plan : {MemoryPlan{}, MemoryPlan{.share = true, .head_strip_rows = 4}}) {
      SCOPED_TRACE("head strips of " + std::to_string(plan.head_strip_rows) + " rows");
      DetectorOptions options = dump_options();
      options.memory = plan;
      Detector detector(model, options);
      Dump dump;
      EXPECT_TRUE(same_boxes(detector.detect(cloud, &dump).boxes, want.boxes));
      EXPECT_TRUE(same_dump(dump, expected));
      detector.detect(synthetic_cloud(9));
      EXPECT_TRUE(same_boxes(detector.detect(cloud).boxes, want.boxes)) << "after another frame";
      const DeviceMemory memory = detector.device_memory();
      EXPECT_LT(memory.activations, memory.activations_unshared);
      EXPECT_LT(memory.total, baseline_memory.total);
    }
  }
}

// No device allocation after the first frame (the Network on the tests' shared context, whose
// allocation counter the Detector does not expose), and the same result every frame.
TEST(Detector, SteadyStateAllocatesNothing) {
  const ModelConfig config = tiny_config();
  const Model model(config, random_model_weights(config, 7));
  auto& context = test::context();
  Network network(context, model, true);
  const PointCloud cloud = synthetic_cloud();
  Dump first_dump;
  const Detection first = network.run(cloud, &first_dump);
  const size_t allocations = context.allocation_count();
  for (int i = 0; i < 2; ++i) {
    Dump dump;
    const Detection again = network.run(cloud, &dump);
    EXPECT_EQ(context.allocation_count(), allocations) << "run " << i + 2;
    EXPECT_TRUE(same_boxes(again.boxes, first.boxes));
    EXPECT_TRUE(same_dump(dump, first_dump));
  }
  // A different frame in between (fewer voxels, then more) allocates nothing either.
  network.run(synthetic_cloud(9));
  network.run(cloud);
  EXPECT_EQ(context.allocation_count(), allocations);
}

TEST(Detector, FullSizeKittiCarConfigOnARealFrame) {
  CN3D_REQUIRE_KITTI();
  const ModelConfig config = load_model_config(test::models_dir() / "kitti-car-code.json");
  const Model model(config, random_model_weights(config, 8));
  const PointCloud cloud = kitti_cloud();
  Detector detector(model);
  const Detection a = detector.detect(cloud);
  const Detection b = detector.detect(cloud);
  std::cout << "[ kitti-car-code " << test::kitti_frames()[0] << " ] " << a.num_voxels
            << " voxels, " << a.candidates << " candidates, " << a.boxes.size() << " boxes; ";
  for (const auto& stage : b.timing) std::cout << stage.stage << " " << stage.ms << " ms, ";
  std::cout << "total " << b.total_ms() << " ms" << std::endl;
  EXPECT_GT(a.num_voxels, 0);
  EXPECT_LE(a.boxes.size(), static_cast<size_t>(config.decode.top_k));
  EXPECT_EQ(a.boxes.size(), std::min(a.candidates, static_cast<size_t>(config.decode.top_k)));
  EXPECT_GT(a.boxes.size(), 0u);
  for (size_t i = 0; i < a.boxes.size(); ++i) {
    const Box& box = a.boxes[i];
    for (float v : {box.score, box.x, box.y, box.z, box.l, box.w, box.h, box.yaw})
      EXPECT_TRUE(std::isfinite(v)) << "box " << i;
    EXPECT_GT(box.score, config.decode.score_threshold) << "box " << i;
    EXPECT_GE(box.cls, 0);
    EXPECT_LT(box.cls, config.num_classes());
    if (i > 0) {
      EXPECT_GE(a.boxes[i - 1].score, box.score) << "not sorted at " << i;
    }
  }
  EXPECT_TRUE(same_boxes(b.boxes, a.boxes)) << "not deterministic";
  EXPECT_EQ(b.candidates, a.candidates);
  EXPECT_EQ(b.num_voxels, a.num_voxels);
}

}  // namespace
}  // namespace cn3d
