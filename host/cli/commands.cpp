#include "host/cli/commands.h"

namespace cn3d::cli {
namespace {

constexpr const char* kProgramCacheHelp =
    "folder of cached kernel binaries, or off (default: $CN3D_PROGRAM_CACHE_DIR, where \"\" or "
    "off turns the cache off; else $XDG_CACHE_HOME/centernet3d-cl/programs; else "
    "~/.cache/centernet3d-cl/programs)";
constexpr const char* kMemoryPlanHelp =
    "planned (default: buffers shared by lifetime, the head in row strips with its 1x1s fused "
    "into the 3x3's Winograd output) or unshared (every buffer its own, the head whole with its "
    "hidden map: the old layout, for A/B checks; same results)";
constexpr const char* kHeadStripRowsHelp =
    "run the head in strips of at most N output rows (default: the memory plan's; more rows "
    "take more device memory; same results)";

}  // namespace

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
       "write a procedural street scan (HDL-64E, KITTI-like) as a KITTI .bin point file",
       {{"seed", "scene seed (default 0)"},
        {"features",
         "floats per point: 4 (x, y, z, reflectance; default) or 5 (then a time lag of 0, for "
         "5-feature configs such as models/nuscenes-paper.json)"},
        {"view",
         "camera (default: the points in the camera's image, like KITTI's velodyne_reduced, "
         "traffic ahead) or full (the 360-degree scan, traffic all around)"},
        {"scene",
         "street (default) or legacy (the first generator's boxes on a plane, kept for golden "
         "files)"},
        {"output", "output .bin path (required)"},
        {"labels", "also write the objects in the camera's view as a KITTI label file"},
        {"calib", "also write the scene's KITTI calib file (image 1242x375)"}},
       run_synth},
      {"detect",
       "detect objects in a point cloud, a folder of them, or the built-in scene",
       {{"model", "model .safetensors file (required; see random-model)"},
        {"points", ".bin point file or folder of them (default: the built-in synthetic scene)"},
        {"seed", "seed of the built-in scene when --points is not given (default 0)"},
        {"device", "device selector (see `devices`)"},
        {"format", "json (default) or kitti"},
        {"output", "folder for one result file per frame (default: stdout)"},
        {"calib",
         "KITTI calib file, or a folder of <frame>.txt (needed by --format kitti, --labels)"},
        {"image-size", "W,H or an image_sizes.txt file (needed by --format kitti)"},
        {"labels", "KITTI label file or folder, drawn as ground truth in --bev"},
        {"bev", "bird's-eye PNG (a folder of <frame>.png for several frames)"},
        {"dump", "write every intermediate tensor of the frame to this .safetensors file"},
        {"threshold", "score threshold (default: the model config's)"},
        {"top-k", "boxes kept per frame (default: the model config's)"},
        {"program-cache", kProgramCacheHelp},
        {"memory-plan", kMemoryPlanHelp},
        {"head-strip-rows", kHeadStripRowsHelp},
        {"verbose", "also print the device memory, the start-up phases and the first frame's time",
         false}},
       run_detect},
      {"bench",
       "time the detector per stage over repeated runs of one frame",
       {{"model", "model .safetensors file (required)"},
        {"points", ".bin point file (default: the built-in synthetic scene)"},
        {"device", "device selector (see `devices`)"},
        {"frames", "timed runs (default 10)"},
        {"warmup", "untimed runs first (default 2)"},
        {"program-cache", kProgramCacheHelp},
        {"memory-plan", kMemoryPlanHelp},
        {"head-strip-rows", kHeadStripRowsHelp},
        {"profile",
         "also print each kernel's device time per frame over the timed runs (events on every "
         "launch: a little slower overall)",
         false}},
       run_bench},
      {"soak",
       "run many frames through one detector: memory and device buffers flat, results identical",
       {{"model", "model .safetensors file (required)"},
        {"points", ".bin file or folder of them, alternated with built-in synthetic scenes"},
        {"device", "device selector (see `devices`)"},
        {"iterations", "frames after warm-up (default 1000)"},
        {"warmup", "frames before the memory baseline is taken (default: every input twice)"},
        {"max-rss-growth-mb", "resident memory growth allowed after warm-up (default 32)"},
        {"log", "CSV with one row per frame (memory, device allocations, digest)"}},
       run_soak},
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
