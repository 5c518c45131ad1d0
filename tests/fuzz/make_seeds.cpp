// Writes the seed corpora of the fuzz targets (tests/fuzz/corpus/<target>/): small valid inputs
// made with the project's own writers, all synthetic (no KITTI data). Run from the fuzz build:
//   build/fuzz/tests/fuzz/fuzz_make_seeds tests/fuzz/corpus
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

#include "host/kitti/calib.h"
#include "host/kitti/label.h"
#include "host/model/model_config.h"
#include "host/model/model_file.h"
#include "host/model/safetensors.h"

namespace {

namespace fs = std::filesystem;

void write(const fs::path& path, const void* data, size_t size) {
  fs::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(static_cast<const char*>(data), static_cast<std::streamsize>(size));
  if (!out) throw std::runtime_error("cannot write " + path.string());
  std::printf("%s: %zu bytes\n", path.string().c_str(), size);
}
void write(const fs::path& path, const std::string& text) { write(path, text.data(), text.size()); }
void write(const fs::path& path, const std::vector<std::byte>& bytes) {
  write(path, bytes.data(), bytes.size());
}

// point_cloud: a feature-count byte, then float32 records.
void point_seeds(const fs::path& dir) {
  const auto cloud = [](uint8_t features, std::vector<float> values) {
    std::vector<std::byte> bytes(1 + values.size() * sizeof(float));
    bytes[0] = static_cast<std::byte>(features);
    std::memcpy(bytes.data() + 1, values.data(), values.size() * sizeof(float));
    return bytes;
  };
  write(dir / "four_features",
        cloud(4, {10.5f, -2.25f, -1.0f, 0.3f, 30.0f, 5.0f, 0.2f, 0.0f, 1e-3f, 0.0f, -3.0f, 1.0f}));
  write(dir / "five_features_nan", cloud(5, {1.0f, 2.0f, 3.0f, 0.5f, 0.0f, NAN, 0.0f, 0.0f, 0.0f,
                                             0.05f, 4.0f, 5.0f, 6.0f, INFINITY, 0.1f}));
}

// calib: a made-up camera (not KITTI's numbers) through format_calib, and a hand-written file
// with the keys in another order, extra keys and CRLF line ends.
void calib_seeds(const fs::path& dir) {
  cn3d::kitti::Calib calib;
  calib.P2 << 700.0, 0.0, 600.0, 45.0, 0.0, 700.0, 180.0, -0.3, 0.0, 0.0, 1.0, 0.005;
  calib.R0_rect << 0.9999, 0.01, -0.005, -0.01, 0.9999, 0.002, 0.005, -0.002, 1.0;
  calib.Tr_velo_to_cam << 0.0, -1.0, 0.0, 0.01, 0.0, 0.0, -1.0, -0.07, 1.0, 0.0, 0.0, -0.27;
  write(dir / "formatted.txt", cn3d::kitti::format_calib(calib));
  write(dir / "hand_written.txt",
        "Tr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0\r\n"
        "R0_rect: 1 0 0 0 1 0 0 0 1\r\n"
        "P1: 1 2 3\r\n"
        "\r\n"
        "P2: 7.2e+02 0 6.1e2 4.5e1 0 7.2e2 1.7e2 0.2 0 0 1 2.7e-3\r\n");
  // Values at the range limit (the finding that added it: 1e300 overflowed the transforms).
  write(dir / "large_values.txt",
        "P2: 1e12 0 0 0 0 1e12 0 0 0 0 1 0\n"
        "R0_rect: 1 0 0 0 1 0 0 0 1\n"
        "Tr_velo_to_cam: 1e12 0 0 -1e12 0 1e12 0 0 0 0 1e12 0\n");
}

// label: ground-truth lines (15 columns) and detections (16, score last).
void label_seeds(const fs::path& dir) {
  write(dir / "ground_truth.txt",
        "Car 0.00 0 -1.57 600.00 170.00 650.50 200.25 1.52 1.63 3.88 2.80 1.65 20.10 -1.62\n"
        "Pedestrian 0.30 1 0.21 100.00 150.00 130.00 230.00 1.80 0.60 0.80 -5.00 1.70 12.00 "
        "0.05\n"
        "DontCare -1 -1 -10 500.00 160.00 520.00 180.00 -1 -1 -1 -1000 -1000 -1000 -10\n");
  cn3d::kitti::Object det;
  det.type = "Cyclist";
  det.alpha = 1.25f;
  det.bbox = {10.0f, 20.0f, 60.0f, 120.0f};
  det.dimensions = {1.7f, 0.6f, 1.8f};
  det.location = {3.0f, 1.6f, 15.5f};
  det.rotation_y = -3.1f;
  det.score = 0.8731f;
  // The finding that added it: a long type and values near FLT_MAX overflowed format_line.
  write(dir / "long_fields.txt", std::string(300, 'T') + " 3e38 0 -3e38 3e38 -3e38 3e38 -3e38 " +
                                     "3e38 -3e38 3e38 -3e38 3e38 -3e38 3e38 -3e38\n");
  write(dir / "detections.txt",
        cn3d::kitti::format_line(det) + "\n\t\n" + cn3d::kitti::format_line(det) + "\r\n");
}

// The smallest grid the config allows (8 x 8 x 17 voxels) and one channel everywhere.
cn3d::ModelConfig tiny_config(cn3d::HeadVariant head, bool velocity) {
  cn3d::ModelConfig config;
  config.name = "fuzz-seed";
  config.classes = {"Car"};
  config.voxel.point_range = {0.0f, -0.8f, -3.0f, 1.6f, 0.8f, 0.4f};
  config.voxel.voxel_size = {0.2f, 0.2f, 0.2f};
  config.voxel.max_voxels = 100;
  config.network.encoder_channels = {1, 1, 1, 1};
  config.network.backbone_channels = 1;
  config.network.head_channels = 1;
  config.network.head = head;
  config.network.velocity = velocity;
  config.validate();
  return config;
}

void model_config_seeds(const fs::path& dir, const fs::path& source_dir) {
  const fs::path models = source_dir / "models";
  for (const char* name : {"tiny-test.json", "kitti-car-code.json", "nuscenes-paper.json"}) {
    std::ifstream in(models / name, std::ios::binary);
    const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (text.empty()) throw std::runtime_error("cannot read " + (models / name).string());
    write(dir / name, text);
  }
  write(dir / "merge_velocity.json", cn3d::to_json(tiny_config(cn3d::HeadVariant::kMerge, true)));
}

void model_file_seeds(const fs::path& dir) {
  for (const auto& [name, head, velocity] :
       {std::tuple{"tiny_split", cn3d::HeadVariant::kSplit, false},
        std::tuple{"tiny_merge_velocity", cn3d::HeadVariant::kMerge, true}}) {
    const cn3d::ModelConfig config = tiny_config(head, velocity);
    const cn3d::Model model(config, cn3d::random_model_weights(config, 7), name);
    write(dir / name, cn3d::serialize_model(model));
  }
  // A plain safetensors file (no model config): the reader's own paths.
  const std::vector<float> weights = {1.0f, -2.0f, 0.5f, 4.0f, 0.0f, 3.25f};
  const std::vector<int64_t> steps = {1000};
  const std::vector<cn3d::TensorToWrite> tensors = {
      cn3d::f32_tensor("layer.weight", {2, 3}, weights), cn3d::i64_tensor("layer.steps", {}, steps),
      cn3d::f32_tensor("empty", {0, 4}, {}),
      // Empty with a huge dimension (the finding that added it: [2^62, 2, 0] overflowed).
      cn3d::f32_tensor("huge_empty", {int64_t{1} << 62, 0, 1}, {})};
  write(dir / "plain", cn3d::serialize_safetensors(tensors, {{"format", "pt"}}));
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s CORPUS_DIR\n", argv[0]);
    return 2;
  }
  const fs::path out = argv[1];
  try {
    point_seeds(out / "point_cloud");
    calib_seeds(out / "calib");
    label_seeds(out / "label");
    model_config_seeds(out / "model_config", CN3D_SOURCE_DIR);
    model_file_seeds(out / "model_file");
  } catch (const std::exception& error) {
    std::fprintf(stderr, "error: %s\n", error.what());
    return 1;
  }
  return 0;
}
