# The file formats (point files, KITTI calib / labels, safetensors, model config and model
# file validation): no OpenCL, so the fuzz targets (tests/fuzz) build them alone.
add_library(cn3d_formats STATIC
  io/point_cloud.cpp
  kitti/calib.cpp
  kitti/label.cpp
  model/model_config.cpp
  model/model_file.cpp
  model/safetensors.cpp
  model/strict_json.cpp
  voxel/voxel_grid.cpp)
target_include_directories(cn3d_formats PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(cn3d_formats PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json
                                   PRIVATE cn3d_warnings)
if(CN3D_BUILD_FUZZERS)
  return()
endif()

# Host-side algorithms, ops (device work through runtime/) and the CLI.
add_library(cn3d_host STATIC
  decode/boxes.cpp
  decode/candidate.cpp
  decode/decode_params.cpp
  eval/iou.cpp
  eval/kitti_eval.cpp
  eval/report.cpp
  io/frame_list.cpp
  kitti/export.cpp
  network/detection_digest.cpp
  network/detector.cpp
  network/network.cpp
  ops/conv2d.cpp
  ops/conv_transpose2d.cpp
  ops/deform_conv2d.cpp
  ops/feature_map.cpp
  ops/head.cpp
  ops/kswarp_peaks.cpp
  ops/sparse_conv.cpp
  ops/sparse_conv_pairs.cpp
  ops/voxel_features.cpp
  sparse/rulebook.cpp
  sparse/sparse_encoder.cpp
  sparse/sparse_encoder_model.cpp
  synth/legacy_scene.cpp
  synth/scene.cpp
  synth/scene_labels.cpp
  synth/street.cpp
  synth/world.cpp
  util/process_memory.cpp
  viz/bev_image.cpp
  voxel/voxelizer.cpp)
# The synthetic scenes are bit-exact across machines: no fused multiply-adds (GCC contracts a*b+c
# by default wherever the target has FMA, e.g. aarch64 or -march=native).
set_source_files_properties(synth/legacy_scene.cpp synth/scene.cpp synth/street.cpp
                            synth/world.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
target_include_directories(cn3d_host PUBLIC "${PROJECT_SOURCE_DIR}")
target_link_libraries(cn3d_host PUBLIC cn3d_formats cn3d_runtime Eigen3::Eigen nlohmann_json::nlohmann_json PNG::PNG
                                PRIVATE cn3d_warnings)

add_executable(centernet3d
  cli/args.cpp
  cli/bench_command.cpp
  cli/commands.cpp
  cli/detect_command.cpp
  cli/devices_command.cpp
  cli/eval_command.cpp
  cli/main.cpp
  cli/progress.cpp
  cli/random_model_command.cpp
  cli/soak_command.cpp
  cli/startup_report.cpp
  cli/synth_command.cpp
  cli/voxelize_command.cpp)
target_link_libraries(centernet3d PRIVATE cn3d_host cn3d_warnings)
