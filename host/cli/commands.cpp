#include "host/cli/commands.h"

namespace cn3d::cli {

const std::vector<Command>& commands() {
  static const std::vector<Command> list = {
      {"devices",
       "list the OpenCL platforms and devices and the one that would be used",
       {{"device",
         "device selector: cpu, gpu, P:D or part of a name (default: $CN3D_DEVICE, "
         "else the first GPU, else the first CPU)"}},
       run_devices},
      {"voxelize",
       "voxelize a point cloud on the device and print its statistics",
       {{"points", "KITTI .bin point file (default: the built-in synthetic scene)"},
        {"seed", "seed of the built-in synthetic scene (default 0)"},
        {"device", "device selector (see `devices`)"},
        {"profile", "print per-kernel device time", false}},
       run_voxelize},
      {"synth",
       "write a procedural LiDAR scene as a KITTI .bin point file",
       {{"seed", "scene seed (default 0)"}, {"output", "output .bin path (required)"}},
       run_synth},
      {"random-model",
       "write a model file with deterministic random weights for a model config",
       {{"config", "model config JSON, e.g. models/kitti-car-code.json (required)"},
        {"seed", "weight seed (default 0)"},
        {"output", "output .safetensors path (required)"}},
       run_random_model},
      {"model-info",
       "load and validate a model file, then print its config and size",
       {{"model", "model .safetensors file (required)"},
        {"config", "also print the full config JSON", false}},
       run_model_info},
      {"eval",
       "KITTI object evaluation (AP|R11, AP|R40: 2D box, BEV, 3D, AOS) of result files",
       {{"labels", "ground-truth label_2 folder (required)"},
        {"detections",
         "folder of KITTI result files, 16 columns with the score last (required); "
         "a frame without a file has no detections"},
        {"frames",
         "frame ids: a comma-separated list or a file with one id per line "
         "(default: every label file)"},
        {"classes", "comma-separated classes (default Car,Pedestrian,Cyclist)"},
        {"output", "write every number as JSON to this file"}},
       run_eval},
  };
  return list;
}

}  // namespace cn3d::cli
