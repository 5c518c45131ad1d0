find_package(GTest REQUIRED)
include(GoogleTest)

# Plain references (one per op) and the shared test support: the OpenCL environment, the
# location of ../shared, near-equality helpers.
add_library(cn3d_test_support STATIC
  support/cl_environment.cpp
  support/head_maps.cpp
  reference/kswarp_peaks.cpp
  reference/sparse_conv.cpp
  reference/conv2d.cpp
  reference/conv_transpose2d.cpp
  reference/deform_conv2d.cpp
  reference/head.cpp
  reference/voxelize.cpp)
target_link_libraries(cn3d_test_support PUBLIC cn3d_host GTest::gtest PRIVATE cn3d_warnings)
target_compile_definitions(cn3d_test_support PUBLIC
  CN3D_DEFAULT_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared"
  CN3D_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# PoCL compiles kernels on first use and caches them here, so repeated test runs are fast.
set(CN3D_TEST_ENV "POCL_CACHE_DIR=${CMAKE_BINARY_DIR}/pocl-cache")

function(cn3d_add_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE cn3d_test_support cn3d_warnings)
  gtest_discover_tests(${name} DISCOVERY_MODE PRE_TEST PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}")
endfunction()

cn3d_add_test(runtime_test runtime_test.cpp)
cn3d_add_test(arena_lifetime_test arena_lifetime_test.cpp)
cn3d_add_test(program_cache_test program_cache_test.cpp)
cn3d_add_test(kernel_build_test kernel_build_test.cpp)
cn3d_add_test(point_cloud_test point_cloud_test.cpp)
cn3d_add_test(voxelize_test voxelize_test.cpp)
cn3d_add_test(kitti_label_test kitti_label_test.cpp)
cn3d_add_test(feature_map_test feature_map_test.cpp)
cn3d_add_test(kswarp_peaks_test kswarp_peaks_test.cpp)
cn3d_add_test(decode_test decode_test.cpp)
cn3d_add_test(kitti_export_test kitti_export_test.cpp)
cn3d_add_test(rulebook_test rulebook_test.cpp)
cn3d_add_test(sparse_conv_test sparse_conv_test.cpp)
cn3d_add_test(sparse_encoder_test sparse_encoder_test.cpp)
cn3d_add_test(conv2d_test conv2d_test.cpp)
cn3d_add_test(conv_transpose2d_test conv_transpose2d_test.cpp)
cn3d_add_test(head_test head_test.cpp)
cn3d_add_test(bev_image_test bev_image_test.cpp)
cn3d_add_test(model_safetensors_test model_safetensors_test.cpp)
cn3d_add_test(model_config_test model_config_test.cpp)
cn3d_add_test(model_file_test model_file_test.cpp)
cn3d_add_test(deform_conv2d_test deform_conv2d_test.cpp)
cn3d_add_test(detector_test detector_test.cpp)
cn3d_add_test(detector_limits_test detector_limits_test.cpp)
cn3d_add_test(device_limits_test device_limits_test.cpp)
cn3d_add_test(synthetic_scene_test synthetic_scene_test.cpp)

# tools/convert_checkpoint.py on the committed fixture checkpoints, loaded by the C++ loader.
add_test(NAME convert_checkpoint
         COMMAND bash "${PROJECT_SOURCE_DIR}/tools/tests/run_converter_test.sh"
                 "$<TARGET_FILE:centernet3d>"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(convert_checkpoint PROPERTIES SKIP_RETURN_CODE 77)

# `centernet3d random-model` / `model-info`: determinism through the CLI and one-line errors.
add_test(NAME cli_random_model
         COMMAND bash "${PROJECT_SOURCE_DIR}/tests/cli_random_model_test.sh"
                 "$<TARGET_FILE:centernet3d>"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
cn3d_add_test(eval_iou_test eval_iou_test.cpp)
cn3d_add_test(eval_ap_test eval_ap_test.cpp)
cn3d_add_test(eval_crosscheck_test eval_crosscheck_test.cpp)
target_compile_definitions(eval_crosscheck_test PRIVATE
  CN3D_EVAL_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data/eval_crosscheck")

# `centernet3d detect` / `synth` / `eval` end to end on the tiny model, and every bad input.
add_test(NAME cli_detect
         COMMAND bash "${PROJECT_SOURCE_DIR}/tests/cli_detect_test.sh" "$<TARGET_FILE:centernet3d>"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(cli_detect PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}")

# Installing Oclgrind changes no default device; under its wrapper it is the only one
# (docs/oclgrind.md). Skips where PoCL or Oclgrind is not installed.
add_test(NAME cli_device_default
         COMMAND bash "${PROJECT_SOURCE_DIR}/tests/cli_device_default_test.sh"
                 "$<TARGET_FILE:centernet3d>"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(cli_device_default PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}"
                     SKIP_RETURN_CODE 77)

# `centernet3d bench --profile`, short: stage rows and a per-kernel table of the timed frames.
add_test(NAME cli_bench
         COMMAND bash "${PROJECT_SOURCE_DIR}/tests/cli_bench_test.sh" "$<TARGET_FILE:centernet3d>"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(cli_bench PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}")

# `centernet3d soak`, short: flat memory and device buffers, identical results, two processes.
add_test(NAME cli_soak
         COMMAND bash "${PROJECT_SOURCE_DIR}/tests/cli_soak_test.sh" "$<TARGET_FILE:centernet3d>"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(cli_soak PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}")

# Parity with the independent PyTorch + spconv reference through its committed golden files
# (tools/reference/make_golden.py regenerates them; CI has no PyTorch).
# The first python3 with numpy (scripts/install-deps.sh installs Debian's python3-numpy; a
# python3 earlier on PATH, e.g. pyenv's, may lack it).
add_test(NAME reference_golden
         COMMAND bash -c "for p in python3 /usr/bin/python3; do $p -c 'import numpy' 2>/dev/null && exec $p \"$@\"; done; echo 'no python3 with numpy'; exit 1"
                 _ "${CMAKE_CURRENT_SOURCE_DIR}/check_reference_golden.py"
                 "$<TARGET_FILE:centernet3d>"
                 "${CMAKE_CURRENT_SOURCE_DIR}/data/reference/tiny-test-m7-s3.json"
                 "${CMAKE_CURRENT_SOURCE_DIR}/data/reference/kitti-car-code-m11-s4.json"
                 "${CMAKE_CURRENT_SOURCE_DIR}/data/reference/kitti-car-small-shipped-s5.json"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(reference_golden PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}")

# scripts/gpu-check.sh on the test device (PoCL in CI) with --allow-cpu --quick: everything it
# does but insist on a GPU, shortened (docs/portability.md).
if(CN3D_BUILD_BENCH)
  add_test(NAME gpu_check_cpu
           COMMAND bash "${PROJECT_SOURCE_DIR}/scripts/gpu-check.sh" --allow-cpu --quick
                   --build "${CMAKE_BINARY_DIR}" --output "${CMAKE_BINARY_DIR}/gpu-check/summary.md"
           WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
  set_tests_properties(gpu_check_cpu PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}" TIMEOUT 900)
endif()

# The suites that launch kernels, with the GPU tunables, under the limits of real GPUs
# (scripts/test-gpu-limits.sh: desktop 256 work-items / 32 KiB, mobile 64 / 16 KiB / 32-bit,
# narrow 16), then every .cl file strictly compiled for SPIR with every option set the runtime
# passed meanwhile and validated as SPIR-V (scripts/check-kernels-strict.sh; docs/portability.md).
set(CN3D_GPU_LIMIT_TESTS)
foreach(profile desktop mobile narrow)
  add_test(NAME gpu_limits_${profile}
           COMMAND bash "${PROJECT_SOURCE_DIR}/scripts/test-gpu-limits.sh" --build "${CMAKE_BINARY_DIR}"
                   --out "${CMAKE_BINARY_DIR}/gpu-limits/${profile}" ${profile}
           WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
  set_tests_properties(gpu_limits_${profile} PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}" TIMEOUT 1800)
  list(APPEND CN3D_GPU_LIMIT_TESTS gpu_limits_${profile})
endforeach()
add_test(NAME kernels_strict
         COMMAND bash "${PROJECT_SOURCE_DIR}/scripts/check-kernels-strict.sh"
                 --cli "$<TARGET_FILE:centernet3d>"
                 "${CMAKE_BINARY_DIR}/gpu-limits/desktop/kernel-builds.log"
                 "${CMAKE_BINARY_DIR}/gpu-limits/mobile/kernel-builds.log"
                 "${CMAKE_BINARY_DIR}/gpu-limits/narrow/kernel-builds.log"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
# After the limit runs (when run together), so their option sets are compiled too.
set_tests_properties(kernels_strict PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}" DEPENDS
                     "${CN3D_GPU_LIMIT_TESTS}")

# The shipped trained model (docs/training.md) against its recorded accuracy, on procedural
# scenes and the real validation frames (those skip without ../shared).
add_test(NAME trained_model
         COMMAND bash "${PROJECT_SOURCE_DIR}/tests/trained_model_test.sh" "$<TARGET_FILE:centernet3d>"
                 "${PROJECT_SOURCE_DIR}/models/kitti-car-small.safetensors"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(trained_model PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}")

# The training pipeline's own checks (tools/train/tests), with Debian's PyTorch
# (tools/train/setup.sh); skipped where it is not installed.
add_test(NAME train_pipeline
         COMMAND bash -c "/usr/bin/python3 -c 'import torch, torchvision' 2>/dev/null || { echo 'skip: no PyTorch for /usr/bin/python3 (run tools/train/setup.sh)'; exit 77; }; exec /usr/bin/python3 tools/reference/tests/run_tests.py tools/train/tests"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(train_pipeline PROPERTIES SKIP_RETURN_CODE 77)

# The installed C++ package: `cmake --install` into a fresh prefix, examples/consumer built
# against it with find_package(centernet3d), one detection equal to the CLI's (docs/install.md).
if(CN3D_BUILD_PACKAGE)
  add_test(NAME consumer_package
           COMMAND bash "${PROJECT_SOURCE_DIR}/tests/consumer_test.sh" "${CMAKE_BINARY_DIR}"
                   "$<TARGET_FILE:centernet3d>"
           WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
  set_tests_properties(consumer_package PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}")
endif()

# The Python package's pytest suite (docs/python.md) in build/py-venv, which python/setup-venv.sh
# builds with `pip install .` (scripts/test.sh runs it first); skipped where it is missing.
add_test(NAME python_bindings
         COMMAND bash -c "[[ -x build/py-venv/bin/python ]] || { echo 'skip: no build/py-venv (run python/setup-venv.sh)'; exit 77; }; exec build/py-venv/bin/python -m pytest -q -p no:cacheprovider python/tests/test_detector.py python/tests/test_points.py"
         WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
set_tests_properties(python_bindings PROPERTIES SKIP_RETURN_CODE 77
                     ENVIRONMENT "${CN3D_TEST_ENV};CN3D_CLI=$<TARGET_FILE:centernet3d>")

# centernet3d.rosbag and centernet3d.batch (docs/rosbag.md, docs/batch.md): pytest in
# build/py-ros-venv (python/setup-batch-env.sh, run by scripts/test.sh); skipped where it is not
# set up. The batch suite starts a two-node Ray cluster on 127.0.0.1 and stops it at the end.
foreach(suite rosbag batch)
  add_test(NAME python_${suite}
           COMMAND bash "${PROJECT_SOURCE_DIR}/python/tests/run_batch_tests.sh"
                   "$<TARGET_FILE:centernet3d>" test_${suite}.py
           WORKING_DIRECTORY "${PROJECT_SOURCE_DIR}")
  set_tests_properties(python_${suite} PROPERTIES ENVIRONMENT "${CN3D_TEST_ENV}"
                       SKIP_RETURN_CODE 77 TIMEOUT 1500)
endforeach()
