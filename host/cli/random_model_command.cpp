#include <iostream>

#include "host/cli/commands.h"
#include "host/model/model_file.h"

namespace cn3d::cli {

int run_random_model(const Args& args) {
  const std::string config_path = args.required("config");
  const std::string output = args.required("output");
  const auto seed = static_cast<uint64_t>(args.get_int("seed", 0, 0, INT64_MAX));
  const ModelConfig config = load_model_config(config_path);
  const Model model(config, random_model_weights(config, seed), config_path);
  write_model_file(output, model);
  size_t parameters = 0;
  for (const auto& spec : model.tensor_specs())
    if (spec.dtype == DType::kF32) parameters += static_cast<size_t>(spec.element_count());
  std::cout << "wrote " << output << ": " << model.tensor_specs().size() << " tensors, "
            << parameters << " parameters, random weights (seed " << seed << ")\n";
  return 0;
}

int run_model_info(const Args& args) {
  const Model model = Model::load(args.required("model"));
  const ModelConfig& c = model.config();
  const Topology& t = model.topology();
  size_t parameters = 0;
  for (const auto& spec : model.tensor_specs())
    if (spec.dtype == DType::kF32) parameters += static_cast<size_t>(spec.element_count());
  std::cout << "model " << model.source() << (c.name.empty() ? "" : " (" + c.name + ")") << "\n"
            << "classes:";
  for (const auto& name : c.classes) std::cout << " " << name;
  std::cout << "\ngrid (D, H, W): " << t.grid_dhw[0] << ", " << t.grid_dhw[1] << ", "
            << t.grid_dhw[2] << "; BEV " << t.bev_channels << " x " << t.bev_height << " x "
            << t.bev_width << "; head maps " << t.head_height << " x " << t.head_width << "\n"
            << "head " << to_string(c.network.head) << (c.network.velocity ? " + velocity" : "")
            << ", kswarp " << to_string(c.decode.kswarp) << ", boxes "
            << to_string(c.decode.box_convention) << ", xy offsets "
            << to_string(c.decode.xy_offset) << "\n"
            << model.tensor_specs().size() << " tensors, " << parameters << " parameters\n";
  if (args.has("config")) std::cout << to_json(c, 2) << "\n";
  return 0;
}

}  // namespace cn3d::cli
