// Model files: the tensor list the config implies (spec §6), random models (deterministic,
// loadable for every shipped config), and every inconsistency between config and tensors is an
// error naming the tensor.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <limits>

#include <unistd.h>

#include "host/model/model_file.h"
#include "tests/support/models_dir.h"

namespace cn3d {
namespace {

ModelConfig shipped(const std::string& name) {
  return load_model_config(test::models_dir() / (name + ".json"));
}

const TensorSpec* find_spec(const std::vector<TensorSpec>& specs, const std::string& name) {
  for (const auto& spec : specs)
    if (spec.name == name) return &spec;
  return nullptr;
}

std::vector<int64_t> shape_of(const std::vector<TensorSpec>& specs, const std::string& name) {
  const TensorSpec* spec = find_spec(specs, name);
  return spec ? spec->shape : std::vector<int64_t>{-1};
}

// The tensors of a model as a writable list, to corrupt one at a time.
std::vector<TensorToWrite> tensors_of(const ModelConfig& config, const ModelWeights& weights) {
  std::vector<TensorToWrite> out;
  for (const auto& spec : expected_tensors(config)) {
    const auto& values = weights.at(spec.name);
    if (spec.dtype == DType::kF32) {
      out.push_back(f32_tensor(spec.name, spec.shape, values));
    } else {
      const std::vector<int64_t> integers(values.begin(), values.end());
      out.push_back(i64_tensor(spec.name, spec.shape, integers));
    }
  }
  return out;
}

std::string load_error(const std::vector<TensorToWrite>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  try {
    Model::from_safetensors(
        SafetensorsFile::parse(serialize_safetensors(tensors, metadata), "m.safetensors"));
  } catch (const std::runtime_error& error) {
    return error.what();
  }
  return "(no error)";
}

#define EXPECT_ERROR(message, fragment) \
  EXPECT_NE(std::string(message).find(fragment), std::string::npos) << (message)

class ModelFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = shipped("tiny-test");
    weights_ = random_model_weights(config_, 3);
    tensors_ = tensors_of(config_, weights_);
    metadata_ = {{kModelConfigMetadataKey, to_json(config_)}};
  }
  std::vector<TensorToWrite>::iterator tensor(const std::string& name) {
    for (auto it = tensors_.begin(); it != tensors_.end(); ++it)
      if (it->name == name) return it;
    ADD_FAILURE() << "no tensor " << name;
    return tensors_.end();
  }
  std::string error() const { return load_error(tensors_, metadata_); }

  ModelConfig config_;
  ModelWeights weights_;
  std::vector<TensorToWrite> tensors_;
  std::map<std::string, std::string> metadata_;
};

TEST(ExpectedTensors, KittiCarCheckpointNamesAndShapes) {
  const auto specs = expected_tensors(shipped("kitti-car-code"));
  EXPECT_EQ(specs.size(), 147u) << "spec §6: 147 state_dict entries";
  int64_t parameters = 0;
  for (const auto& spec : specs)
    if (spec.dtype == DType::kF32) parameters += spec.element_count();
  EXPECT_NEAR(static_cast<double>(parameters), 2.64e6, 0.02e6) << "spec §6: about 2.64 M";
  using S = std::vector<int64_t>;
  EXPECT_EQ(shape_of(specs, "middle_encoder.conv0.0.weight"), (S{3, 3, 3, 4, 16}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.conv0.3.weight"), (S{3, 3, 3, 16, 16}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.down0.0.weight"), (S{3, 3, 3, 16, 32}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.conv1.3.weight"), (S{3, 3, 3, 32, 32}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.down1.0.weight"), (S{3, 3, 3, 32, 64}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.conv2.6.weight"), (S{3, 3, 3, 64, 64}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.down2.0.weight"), (S{3, 3, 3, 64, 64}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.conv3.6.weight"), (S{3, 3, 3, 64, 64}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.down3.0.weight"), (S{3, 1, 1, 64, 64}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.down3.1.running_var"), (S{64}));
  EXPECT_EQ(shape_of(specs, "middle_encoder.conv0.1.num_batches_tracked"), (S{}));
  EXPECT_EQ(find_spec(specs, "middle_encoder.conv0.1.num_batches_tracked")->dtype, DType::kI64);
  EXPECT_EQ(shape_of(specs, "backbone.blocks.0.0.weight"), (S{128, 128, 3, 3}));
  EXPECT_EQ(shape_of(specs, "backbone.blocks.0.9.weight"), (S{128, 128, 3, 3}));
  EXPECT_EQ(shape_of(specs, "backbone.blocks.0.10.running_mean"), (S{128}));
  EXPECT_EQ(shape_of(specs, "backbone.deblocks.0.0.conv.offset_mask_conv.weight"),
            (S{27, 128, 3, 3}));
  EXPECT_EQ(shape_of(specs, "backbone.deblocks.0.0.conv.offset_mask_conv.bias"), (S{27}));
  EXPECT_EQ(shape_of(specs, "backbone.deblocks.0.0.conv.dcnv2.weight"), (S{128, 128, 3, 3}));
  EXPECT_EQ(shape_of(specs, "backbone.deblocks.0.0.conv.dcnv2.bias"), (S{128}));
  EXPECT_EQ(shape_of(specs, "backbone.deblocks.0.0.actf.0.weight"), (S{128}));
  EXPECT_EQ(shape_of(specs, "backbone.deblocks.0.1.weight"), (S{128, 128, 2, 2}));
  EXPECT_EQ(shape_of(specs, "backbone.deblocks.0.2.running_var"), (S{128}));
  for (const char* module :
       {"center_pred", "xy_pred", "z_pred", "dim_pred", "dir_pred", "corner_pred"}) {
    const std::string prefix = std::string("bbox_head.") + module;
    EXPECT_EQ(shape_of(specs, prefix + ".0.weight"), (S{128, 128, 3, 3})) << module;
    EXPECT_EQ(shape_of(specs, prefix + ".0.bias"), (S{128})) << module;
  }
  EXPECT_EQ(shape_of(specs, "bbox_head.center_pred.2.weight"), (S{1, 128, 1, 1}));
  EXPECT_EQ(shape_of(specs, "bbox_head.xy_pred.2.weight"), (S{2, 128, 1, 1}));
  EXPECT_EQ(shape_of(specs, "bbox_head.z_pred.2.bias"), (S{1}));
  EXPECT_EQ(shape_of(specs, "bbox_head.dim_pred.2.weight"), (S{3, 128, 1, 1}));
  EXPECT_EQ(shape_of(specs, "bbox_head.dir_pred.2.bias"), (S{2}));
  EXPECT_EQ(shape_of(specs, "bbox_head.corner_pred.2.bias"), (S{1}));
  EXPECT_EQ(find_spec(specs, "bbox_head.reg_pred.2.weight"), nullptr);
}

TEST(ExpectedTensors, VariantsChangeTheHead) {
  using S = std::vector<int64_t>;
  const auto three = expected_tensors(shipped("kitti-3class-paper"));
  EXPECT_EQ(shape_of(three, "bbox_head.center_pred.2.weight"), (S{3, 128, 1, 1}));
  EXPECT_EQ(shape_of(three, "bbox_head.corner_pred.2.bias"), (S{3}));
  const auto nus = expected_tensors(shipped("nuscenes-paper"));
  EXPECT_EQ(nus.size(), 151u);
  EXPECT_EQ(shape_of(nus, "middle_encoder.conv0.0.weight"), (S{3, 3, 3, 5, 16}));
  EXPECT_EQ(shape_of(nus, "bbox_head.center_pred.2.weight"), (S{10, 128, 1, 1}));
  EXPECT_EQ(shape_of(nus, "bbox_head.vel_pred.2.weight"), (S{2, 128, 1, 1}));
  ModelConfig merge = shipped("kitti-3class-paper");
  merge.network.head = HeadVariant::kMerge;
  const auto specs = expected_tensors(merge);
  EXPECT_EQ(specs.size(), 147u - 3u * 4u);  // 3 head modules of 4 tensors instead of 6
  EXPECT_EQ(shape_of(specs, "bbox_head.reg_pred.2.weight"), (S{8, 128, 1, 1}));
  EXPECT_EQ(find_spec(specs, "bbox_head.xy_pred.0.weight"), nullptr);
  // Reduced widths and a shallow grid move the BEV channel count (c3 x output depth).
  ModelConfig narrow = shipped("tiny-test");
  narrow.network.encoder_channels = {4, 8, 8, 12};
  narrow.network.backbone_channels = 24;
  narrow.network.head_channels = 16;
  const auto small = expected_tensors(narrow);
  EXPECT_EQ(shape_of(small, "backbone.blocks.0.0.weight"), (S{24, 24, 3, 3}));  // 12 x 2 BEV
  EXPECT_EQ(shape_of(small, "backbone.blocks.0.3.weight"), (S{24, 24, 3, 3}));
  EXPECT_EQ(shape_of(small, "bbox_head.dim_pred.0.weight"), (S{16, 24, 3, 3}));
  EXPECT_EQ(shape_of(small, "middle_encoder.down2.0.weight"), (S{3, 3, 3, 8, 12}));
}

TEST(RandomModel, DeterministicAndSeedDependent) {
  const ModelConfig config = shipped("tiny-test");
  const auto a = serialize_model(Model(config, random_model_weights(config, 5)));
  const auto b = serialize_model(Model(config, random_model_weights(config, 5)));
  const auto c = serialize_model(Model(config, random_model_weights(config, 6)));
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  // A fixed value pins the generator and the initialisation (a change to either shows here).
  const ModelWeights weights = random_model_weights(config, 5);
  EXPECT_EQ(weights.at("bbox_head.center_pred.2.bias")[0], -2.1972246f);
}

TEST(RandomModel, SaneValues) {
  const ModelConfig config = shipped("kitti-car-code");
  const Model model(config, random_model_weights(config, 1));
  for (const auto& spec : model.tensor_specs()) {
    if (spec.dtype != DType::kF32) continue;
    const auto values = model.tensor(spec.name);
    float largest = 0.0f;
    for (const float v : values) largest = std::max(largest, std::fabs(v));
    EXPECT_LT(largest, 5.0f) << spec.name;
    if (spec.name.ends_with(".running_var")) {
      for (const float v : values) EXPECT_GE(v, 0.5f) << spec.name;
    }
  }
  const BatchNorm bn = model.batch_norm("middle_encoder.conv0.1");
  EXPECT_EQ(bn.weight.size(), 16u);
  EXPECT_EQ(bn.eps, 1e-3f);
  const ChannelAffine affine = fold_batch_norm(bn);
  for (const float s : affine.scale) EXPECT_TRUE(s > 0.5f && s < 2.0f);
  // Code box convention: dim_pred biases are (w, l, h) of a car.
  EXPECT_EQ(model.tensor("bbox_head.dim_pred.2.bias")[1], 3.9f);
}

TEST(RandomModel, EveryShippedConfigWritesAndLoads) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("cn3d_model_file_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  for (const char* name : {"kitti-car-code", "kitti-3class-paper", "nuscenes-paper", "tiny-test"}) {
    SCOPED_TRACE(name);
    const ModelConfig config = shipped(name);
    const Model model(config, random_model_weights(config, 11));
    const auto path = dir / (std::string(name) + ".safetensors");
    write_model_file(path, model);
    const Model loaded = Model::load(path);
    EXPECT_EQ(to_json(loaded.config()), to_json(config));
    EXPECT_EQ(loaded.weights(), model.weights());
    EXPECT_EQ(loaded.tensor_specs().size(), expected_tensors(config).size());
    EXPECT_EQ(loaded.shape("middle_encoder.conv0.0.weight")[3], config.voxel.num_point_features);
  }
  std::filesystem::remove_all(dir);
}

TEST_F(ModelFileTest, LoadsAndServesTensors) {
  const Model model = Model::from_safetensors(
      SafetensorsFile::parse(serialize_safetensors(tensors_, metadata_), "m.safetensors"));
  EXPECT_EQ(model.tensor("backbone.blocks.0.0.weight").size(), 128u * 128u * 9u);
  EXPECT_EQ(model.shape("backbone.deblocks.0.1.weight"), (std::vector<int64_t>{128, 128, 2, 2}));
  EXPECT_EQ(model.tensor("middle_encoder.conv0.1.num_batches_tracked")[0], 1000.0f);
  const BatchNorm bn = model.batch_norm("backbone.deblocks.0.0.actf.0");
  EXPECT_EQ(bn.running_var.size(), 128u);
  const auto var = model.tensor("backbone.deblocks.0.0.actf.0.running_var");
  EXPECT_TRUE(std::equal(var.begin(), var.end(), bn.running_var.begin()));
  EXPECT_THROW(model.tensor("backbone.nope"), ModelFileError);
  EXPECT_THROW(model.shape("backbone.nope"), ModelFileError);
  EXPECT_THROW(model.batch_norm("backbone.blocks.0.0"), ModelFileError);  // a conv, not a BN
}

TEST_F(ModelFileTest, MissingTensor) {
  tensors_.erase(tensor("backbone.blocks.0.4.running_var"));
  EXPECT_ERROR(error(), "m.safetensors: missing tensor 'backbone.blocks.0.4.running_var'");
  tensors_.erase(tensor("bbox_head.z_pred.2.bias"));
  EXPECT_ERROR(error(), "(and 1 more)");
}

TEST_F(ModelFileTest, ExtraTensor) {
  tensors_.push_back(f32_tensor("bbox_head.vel_pred.2.bias", {2}, std::vector<float>{0, 0}));
  EXPECT_ERROR(error(), "unexpected tensor 'bbox_head.vel_pred.2.bias'");
}

TEST_F(ModelFileTest, WrongShape) {
  auto it = tensor("middle_encoder.conv1.0.weight");
  it->shape = {32, 3, 3, 3, 32};  // spconv 2.x order
  EXPECT_ERROR(error(),
               "tensor 'middle_encoder.conv1.0.weight' has shape [32, 3, 3, 3, 32], expected "
               "[3, 3, 3, 32, 32]");
}

TEST_F(ModelFileTest, WrongDtype) {
  auto it = tensor("backbone.blocks.0.0.weight");
  std::vector<std::byte> doubled(it->bytes.size() * 2);
  it->dtype = DType::kF64;
  it->bytes = doubled;
  EXPECT_ERROR(error(), "tensor 'backbone.blocks.0.0.weight' has dtype F64, expected F32");
  SetUp();
  auto count = tensor("backbone.blocks.0.1.num_batches_tracked");
  *count = f32_tensor(count->name, {}, std::vector<float>{3.0f});
  EXPECT_ERROR(error(), "has dtype F32, expected I64");
  SetUp();
  auto half = tensor("bbox_head.xy_pred.2.bias");
  half->dtype = DType::kF16;
  half->bytes.resize(4);
  EXPECT_ERROR(error(), "tensor 'bbox_head.xy_pred.2.bias' has dtype F16, expected F32");
}

TEST_F(ModelFileTest, BadValues) {
  auto it = tensor("backbone.blocks.0.7.running_var");
  std::vector<float> var(128, 1.0f);
  var[5] = -1.0f;
  *it = f32_tensor(it->name, {128}, var);
  EXPECT_ERROR(error(), "tensor 'backbone.blocks.0.7.running_var' holds a negative value");
  var[5] = std::numeric_limits<float>::quiet_NaN();
  *it = f32_tensor(it->name, {128}, var);
  EXPECT_ERROR(error(), "tensor 'backbone.blocks.0.7.running_var' holds NaN or Inf");
  SetUp();
  auto count = tensor("middle_encoder.conv0.1.num_batches_tracked");
  *count = i64_tensor(count->name, {}, std::vector<int64_t>{-4});
  EXPECT_ERROR(error(), "holds a negative value");
}

TEST_F(ModelFileTest, ConfigProblems) {
  metadata_.clear();
  EXPECT_ERROR(error(), "m.safetensors: no model config (metadata key \"centernet3d.config\"");
  metadata_[kModelConfigMetadataKey] = "{not json";
  EXPECT_ERROR(error(), "m.safetensors: model config: invalid JSON");
  ModelConfig other = config_;
  other.decode.top_k = 0;
  metadata_[kModelConfigMetadataKey] = to_json(other);
  EXPECT_ERROR(error(), "m.safetensors: model config: decode.top_k must be in");
  // A 1-class config over the 3-class tensors: the head shapes disagree.
  other = config_;
  other.classes = {"Car"};
  metadata_[kModelConfigMetadataKey] = to_json(other);
  EXPECT_ERROR(
      error(),
      "tensor 'bbox_head.center_pred.2.weight' has shape [3, 128, 1, 1], expected [1, 128, 1, 1]");
  // Velocity asked for but not in the file.
  other = config_;
  other.network.velocity = true;
  metadata_[kModelConfigMetadataKey] = to_json(other);
  EXPECT_ERROR(error(), "missing tensor 'bbox_head.vel_pred.0.weight' (and 3 more)");
}

TEST_F(ModelFileTest, InMemoryModelIsValidatedToo) {
  ModelWeights weights = weights_;
  weights.erase("bbox_head.dir_pred.0.bias");
  EXPECT_THROW(Model(config_, weights), ModelFileError);
  weights = weights_;
  weights["bbox_head.dir_pred.0.bias"].push_back(1.0f);
  EXPECT_THROW(Model(config_, weights), ModelFileError);
  weights = weights_;
  weights["middle_encoder.conv0.1.num_batches_tracked"] = {2.5f};
  EXPECT_THROW(Model(config_, weights), ModelFileError);
  EXPECT_THROW(Model::load("/nonexistent.safetensors"), SafetensorsError);
}

}  // namespace
}  // namespace cn3d
