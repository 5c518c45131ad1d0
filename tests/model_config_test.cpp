// The model config: the shipped configs parse to what the spec says, the canonical JSON round
// trips exactly, and every bad value is a ModelConfigError naming the field.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "host/model/model_config.h"
#include "tests/support/models_dir.h"

namespace cn3d {
namespace {

using json = nlohmann::json;

json base_document() {
  std::ifstream in(test::models_dir() / "kitti-car-code.json");
  return json::parse(in);
}

std::string error_of_text(const std::string& text) {
  try {
    parse_model_config(text);
  } catch (const ModelConfigError& error) {
    return error.what();
  }
  return "(no error)";
}

// The KITTI Car config with the value at `pointer` replaced (or removed when `value` is null
// and `remove` is set).
std::string error_with(const std::string& pointer, const json& value, bool remove = false) {
  json doc = base_document();
  if (remove)
    doc.at(json::json_pointer(pointer).parent_pointer()).erase(json::json_pointer(pointer).back());
  else
    doc[json::json_pointer(pointer)] = value;
  return error_of_text(doc.dump());
}

#define EXPECT_ERROR(message, fragment) \
  EXPECT_NE(std::string(message).find(fragment), std::string::npos) << (message)

TEST(ModelConfig, KittiCarCodeForm) {
  const ModelConfig config = load_model_config(test::models_dir() / "kitti-car-code.json");
  EXPECT_EQ(config.classes, (std::vector<std::string>{"Car"}));
  EXPECT_EQ(config.voxel.num_point_features, 4);
  EXPECT_EQ(config.voxel.max_points_per_voxel, 5);
  EXPECT_EQ(config.voxel.max_voxels, 40000);
  EXPECT_EQ(config.network.head, HeadVariant::kSplit);
  EXPECT_EQ(config.decode.kswarp, KsWarpForm::kCode);
  EXPECT_EQ(config.decode.box_convention, BoxConvention::kCode);
  EXPECT_FALSE(config.decode.code_yaw_offset);
  EXPECT_EQ(config.decode.xy_offset, XyOffset::kUnit);
  EXPECT_EQ(config.decode.top_k, 50);
  EXPECT_EQ(config.decode.score_threshold, 0.1f);
  EXPECT_EQ(config.network.batch_norm_eps, 1e-3f);

  // Spec §2-§4 sizes.
  const Topology t = make_topology(config);
  EXPECT_EQ(t.grid_dhw, (std::array<int64_t, 3>{40, 1600, 1408}));
  ASSERT_EQ(t.encoder.size(), 14u);
  const std::array<std::array<int64_t, 3>, 14> out = {{{40, 1600, 1408},
                                                       {40, 1600, 1408},
                                                       {20, 800, 704},
                                                       {20, 800, 704},
                                                       {20, 800, 704},
                                                       {10, 400, 352},
                                                       {10, 400, 352},
                                                       {10, 400, 352},
                                                       {10, 400, 352},
                                                       {5, 200, 176},
                                                       {5, 200, 176},
                                                       {5, 200, 176},
                                                       {5, 200, 176},
                                                       {2, 200, 176}}};
  for (size_t i = 0; i < 14; ++i) EXPECT_EQ(t.encoder[i].output_dhw, out[i]) << i;
  EXPECT_EQ(t.encoder[0].prefix, "middle_encoder.conv0.0");
  EXPECT_EQ(t.encoder[0].bn_prefix, "middle_encoder.conv0.1");
  EXPECT_EQ(t.encoder[2].prefix, "middle_encoder.down0.0");
  EXPECT_EQ(t.encoder[2].kind, SparseConvKind::kStrided);
  EXPECT_EQ(t.encoder[2].rulebook, "down0");
  EXPECT_EQ(t.encoder[8].prefix, "middle_encoder.conv2.6");
  EXPECT_EQ(t.encoder[8].bn_prefix, "middle_encoder.conv2.7");
  EXPECT_EQ(t.encoder[13].kernel, (std::array<int, 3>{3, 1, 1}));
  EXPECT_EQ(t.encoder[13].stride, (std::array<int, 3>{2, 1, 1}));
  EXPECT_EQ(t.encoder[13].padding, (std::array<int, 3>{0, 0, 0}));
  EXPECT_EQ(t.bev_channels, 128);
  EXPECT_EQ(t.bev_height, 200);
  EXPECT_EQ(t.bev_width, 176);
  EXPECT_EQ(t.head_height, 400);
  EXPECT_EQ(t.head_width, 352);
  ASSERT_EQ(t.head.size(), 6u);
  EXPECT_EQ(t.head[0].name, "center_pred");
  EXPECT_EQ(t.head[0].out_channels, 1);
  EXPECT_EQ(t.head[4].activation, (std::vector<Activation>{Activation::kTanh, Activation::kTanh}));
}

TEST(ModelConfig, ShippedConfigsParseAndRoundTrip) {
  for (const char* name : {"kitti-car-code", "kitti-3class-paper", "nuscenes-paper", "tiny-test"}) {
    SCOPED_TRACE(name);
    const ModelConfig config =
        load_model_config(test::models_dir() / (std::string(name) + ".json"));
    EXPECT_EQ(config.name, name);
    const std::string canonical = to_json(config);
    const ModelConfig again = parse_model_config(canonical);
    EXPECT_EQ(to_json(again), canonical);
    EXPECT_EQ(again.voxel.point_range, config.voxel.point_range);
    EXPECT_EQ(again.voxel.voxel_size, config.voxel.voxel_size);
    EXPECT_EQ(again.classes, config.classes);
    EXPECT_EQ(to_json(parse_model_config(to_json(config, 2))), canonical);
  }
  EXPECT_NE(to_json(load_model_config(test::models_dir() / "kitti-car-code.json")).find("70.4,"),
            std::string::npos)
      << "floats written in their shortest exact form";
}

TEST(ModelConfig, NuScenesAndThreeClass) {
  const ModelConfig nus = load_model_config(test::models_dir() / "nuscenes-paper.json");
  EXPECT_EQ(nus.num_classes(), 10);
  EXPECT_EQ(nus.voxel.num_point_features, 5);
  EXPECT_TRUE(nus.network.velocity);
  const Topology t = make_topology(nus);
  EXPECT_EQ(t.grid_dhw, (std::array<int64_t, 3>{40, 1440, 1440}));
  EXPECT_EQ(t.head_height, 360);
  EXPECT_EQ(t.head.back().name, "vel_pred");
  EXPECT_EQ(t.head.front().out_channels, 10);

  const ModelConfig three = load_model_config(test::models_dir() / "kitti-3class-paper.json");
  EXPECT_EQ(three.classes, (std::vector<std::string>{"Car", "Pedestrian", "Cyclist"}));
  EXPECT_EQ(three.decode.kswarp, KsWarpForm::kPaper);
  EXPECT_EQ(three.decode.box_convention, BoxConvention::kPaper);
}

TEST(ModelConfig, MergeHead) {
  json doc = base_document();
  doc["network"]["head"] = "merge";
  doc["network"]["velocity"] = true;
  const Topology t = make_topology(parse_model_config(doc.dump()));
  ASSERT_EQ(t.head.size(), 3u);
  EXPECT_EQ(t.head[1].name, "reg_pred");
  EXPECT_EQ(t.head[1].out_channels, 10);
  EXPECT_EQ(t.head[1].activation[0], Activation::kSigmoid);
  EXPECT_EQ(t.head[1].activation[2], Activation::kNone);
  EXPECT_EQ(t.head[1].activation[7], Activation::kTanh);
  EXPECT_EQ(t.head[1].activation[9], Activation::kNone);
}

TEST(ModelConfig, InvalidDocuments) {
  EXPECT_ERROR(error_of_text("{"), "model config: invalid JSON");
  EXPECT_ERROR(error_of_text(""), "invalid JSON");
  EXPECT_ERROR(error_of_text("[]"), "document must be an object");
  EXPECT_ERROR(error_of_text(std::string(100000, '[') + std::string(100000, ']')),
               "nested deeper than");
  EXPECT_ERROR(error_of_text(std::string(2 << 20, ' ')), "is larger than");
  const std::string document = base_document().dump();
  const std::string duplicate = R"({"version": 1, )" + document.substr(1);
  EXPECT_ERROR(error_of_text(duplicate), "duplicate key \"version\"");
  EXPECT_THROW(load_model_config("/nonexistent/config.json"), ModelConfigError);
}

TEST(ModelConfig, KeysAndTypes) {
  EXPECT_ERROR(error_with("/colour", "red"), "model config: colour is not a known key");
  EXPECT_ERROR(error_with("/network/dropout", 0.5), "network.dropout is not a known key");
  EXPECT_ERROR(error_with("/decode/nms", true), "decode.nms is not a known key");
  EXPECT_ERROR(error_with("/classes", nullptr, true), "classes is missing");
  EXPECT_ERROR(error_with("/voxelization/max_voxels", nullptr, true),
               "voxelization.max_voxels is missing");
  EXPECT_ERROR(error_with("/decode/kswarp", nullptr, true), "decode.kswarp is missing");
  EXPECT_ERROR(error_with("/version", 2), "version is 2; this runtime reads version 1");
  EXPECT_ERROR(error_with("/voxelization/max_voxels", 1.5),
               "voxelization.max_voxels must be an integer");
  EXPECT_ERROR(error_with("/voxelization/max_voxels", "40000"), "must be an integer");
  EXPECT_ERROR(error_with("/voxelization/point_range", json::array({0, 1, 2})),
               "voxelization.point_range must be an array of 6 numbers");
  EXPECT_ERROR(error_with("/voxelization/point_range/3", 1e39), "point_range[3] must be a finite");
  EXPECT_ERROR(error_with("/voxelization", 5), "voxelization must be an object");
  EXPECT_ERROR(error_with("/network/velocity", 1), "network.velocity must be true or false");
  EXPECT_ERROR(error_with("/name", 3), "name must be a string");
}

TEST(ModelConfig, EnumsAndSwitches) {
  EXPECT_ERROR(error_with("/decode/kswarp", "bilinear"),
               "decode.kswarp must be one of paper, code, off, got \"bilinear\"");
  EXPECT_ERROR(error_with("/decode/box_convention", "kitti"),
               "decode.box_convention must be one of");
  EXPECT_ERROR(error_with("/network/head", "fused"), "network.head must be one of split, merge");
  EXPECT_ERROR(error_with("/network/topology", "pointpillars"),
               "network.topology must be \"centernet3d\"");
  json doc = base_document();
  doc["decode"]["box_convention"] = "paper";
  doc["decode"]["code_yaw_offset"] = true;
  EXPECT_ERROR(error_of_text(doc.dump()), "decode.code_yaw_offset applies only to box_convention");
  EXPECT_EQ(error_with("/decode/code_yaw_offset", true), "(no error)");
  EXPECT_EQ(error_with("/decode/kswarp", "off"), "(no error)");
  EXPECT_ERROR(error_with("/decode/xy_offset", "middle"),
               "decode.xy_offset must be one of unit, centred, got \"middle\"");
  EXPECT_EQ(error_with("/decode/xy_offset", "centred"), "(no error)");
}

// decode.xy_offset "centred" gives dx, dy the sigmoid − 0.5 in both head variants; nothing else
// changes.
TEST(ModelConfig, CentredOffsetsChangeOnlyTheOffsetActivations) {
  ModelConfig config = load_model_config(test::models_dir() / "kitti-car-small.json");
  for (const HeadVariant variant : {HeadVariant::kSplit, HeadVariant::kMerge}) {
    config.network.head = variant;
    config.decode.xy_offset = XyOffset::kUnit;
    const Topology unit = make_topology(config);
    config.decode.xy_offset = XyOffset::kCentred;
    const Topology centred = make_topology(config);
    ASSERT_EQ(unit.head.size(), centred.head.size());
    for (size_t m = 0; m < unit.head.size(); ++m)
      for (size_t c = 0; c < unit.head[m].activation.size(); ++c) {
        const bool offset =
            (unit.head[m].name == "xy_pred" || unit.head[m].name == "reg_pred") && c < 2;
        EXPECT_EQ(unit.head[m].activation[c],
                  offset ? Activation::kSigmoid : centred.head[m].activation[c]);
        if (offset) {
          EXPECT_EQ(centred.head[m].activation[c], Activation::kCentredSigmoid);
        }
      }
    EXPECT_EQ(parse_model_config(to_json(config)).decode.xy_offset, XyOffset::kCentred);
  }
}

TEST(ModelConfig, Classes) {
  EXPECT_ERROR(error_with("/classes", json::array()), "classes must list 1 to 32");
  EXPECT_ERROR(error_with("/classes", json::array({"Car", "Car"})), "classes[1] repeats \"Car\"");
  EXPECT_ERROR(error_with("/classes", json::array({"Big car"})), "classes[0] must be 1 to 64");
  EXPECT_ERROR(error_with("/classes", json::array({""})), "classes[0] must be");
  EXPECT_ERROR(error_with("/classes", json::array({7})), "classes[0] must be a string");
  json many = json::array();
  for (int i = 0; i < 33; ++i) many.push_back(std::string("class") + std::to_string(i));
  EXPECT_ERROR(error_with("/classes", many), "classes must list 1 to 32");
}

TEST(ModelConfig, AbsurdVoxelization) {
  EXPECT_ERROR(error_with("/voxelization/voxel_size/0", 0),
               "voxelization.voxel_size.x must be a positive");
  EXPECT_ERROR(error_with("/voxelization/voxel_size/2", -0.1),
               "voxelization.voxel_size.z must be a positive");
  EXPECT_ERROR(error_with("/voxelization/point_range/4", -50),
               "voxelization.point_range.y max must exceed min");
  // 10^12 cells and more: refused before anything is sized from them.
  EXPECT_ERROR(error_with("/voxelization/voxel_size", json::array({0.001, 0.001, 0.0002})),
               "voxelization.voxel_size");
  EXPECT_ERROR(error_with("/voxelization/voxel_size", json::array({1e-7, 1e-7, 1e-7})),
               "voxels along the axis");
  // Per axis fine, but a BEV plane of 5.6e9 cells.
  EXPECT_ERROR(error_with("/voxelization/voxel_size", json::array({0.001, 0.001, 0.1})),
               "over the runtime's limit");
  EXPECT_ERROR(error_with("/voxelization/voxel_size/0", 0.3), "both must be multiples of 8");
  EXPECT_ERROR(error_with("/voxelization/voxel_size/2", 0.5),
               "reduces to nothing at middle_encoder.down3.0");
  EXPECT_ERROR(error_with("/voxelization/max_voxels", 0), "voxelization.max_voxels must be in");
  EXPECT_ERROR(error_with("/voxelization/max_voxels", -5), "max_voxels must be in");
  EXPECT_ERROR(error_with("/voxelization/max_voxels", 1000000000000LL), "max_voxels must be in");
  EXPECT_ERROR(error_with("/voxelization/max_voxels", 18446744073709551615ULL),
               "max_voxels must be in");
  EXPECT_ERROR(error_with("/voxelization/max_points_per_voxel", 0),
               "max_points_per_voxel must be in");
  EXPECT_ERROR(error_with("/voxelization/num_point_features", 3),
               "voxelization.num_point_features must be at least 4");
  EXPECT_ERROR(error_with("/voxelization/num_point_features", 40), "num_point_features must be in");
}

TEST(ModelConfig, AbsurdNetworkAndDecode) {
  EXPECT_ERROR(error_with("/network/encoder_channels", json::array({16, 32, 64})),
               "network.encoder_channels must be an array of 4");
  EXPECT_ERROR(error_with("/network/encoder_channels/1", 0),
               "network.encoder_channels[1] must be in 1..1024");
  EXPECT_ERROR(error_with("/network/backbone_channels", 5000),
               "network.backbone_channels must be in");
  EXPECT_ERROR(error_with("/network/head_channels", -1), "network.head_channels must be in");
  EXPECT_ERROR(error_with("/network/batch_norm_eps", 0),
               "network.batch_norm_eps must be in (0, 1]");
  EXPECT_ERROR(error_with("/network/leaky_relu_slope", 1.5), "network.leaky_relu_slope");
  EXPECT_ERROR(error_with("/decode/top_k", 0), "decode.top_k must be in 1..4096");
  EXPECT_ERROR(error_with("/decode/top_k", 100000), "decode.top_k must be in");
  EXPECT_ERROR(error_with("/decode/score_threshold", -0.1),
               "decode.score_threshold must be in [0, 2]");
  EXPECT_ERROR(error_with("/decode/score_threshold", 3), "decode.score_threshold");
  EXPECT_ERROR(error_with("/decode/score_threshold", "0.1"),
               "decode.score_threshold must be a number");
}

}  // namespace
}  // namespace cn3d
