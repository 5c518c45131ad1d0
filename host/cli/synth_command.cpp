#include <iostream>

#include "host/cli/commands.h"
#include "host/synth/scene.h"

namespace cn3d::cli {

int run_synth(const Args& args) {
  SceneOptions options;
  options.seed = static_cast<uint64_t>(args.get_int("seed", 0, 0, INT64_MAX));
  const std::string output = args.required("output");
  const SyntheticScene scene = make_synthetic_scene(options);
  write_point_file(output, scene.points);
  std::cout << "wrote " << scene.points.size() << " points, " << scene.objects.size()
            << " objects to " << output << "\n";
  return 0;
}

}  // namespace cn3d::cli
