// A live Detector at its limits (issue 9): device errors in the middle of a frame (out of
// resources, a lost device), a device too small for the model, kernel builds that fail, and
// inputs at the edges: 10 million points, an empty cloud, points at 1e30, the voxel cap.
// Every failure must be an exception carrying the CL error name, and afterwards the Detector
// either gives bit-identical results again or says it is unusable.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include "host/model/model_config.h"
#include "host/model/model_file.h"
#include "host/network/detection_digest.h"
#include "host/network/detector.h"
#include "host/network/network.h"
#include "host/synth/scene.h"
#include "runtime/error.h"
#include "tests/support/cl_environment.h"
#include "tests/support/models_dir.h"

namespace cn3d {
namespace {

const Model& tiny_model() {
  static const Model model = [] {
    const ModelConfig config = load_model_config(test::models_dir() / "tiny-test.json");
    return Model(config, random_model_weights(config, 5));
  }();
  return model;
}

const PointCloud& scene() {
  static const PointCloud cloud = make_synthetic_scene({.seed = 4}).points;
  return cloud;
}

std::string error_of(const std::function<void()>& action) {
  try {
    action();
  } catch (const std::exception& error) {
    return error.what();
  }
  return "(no error)";
}

TEST(DetectorLimits, DeviceErrorMidFrameThrowsAndTheDetectorRecovers) {
  Detector detector(tiny_model());
  const uint64_t expected = detection_digest(detector.detect(scene()));
  const size_t before = detector.context().enqueue_count();
  detector.detect(scene());
  const size_t per_frame = detector.context().enqueue_count() - before;
  ASSERT_GT(per_frame, 4u);
  // A failure in the first, an early, a middle and the last kernel of the frame.
  for (size_t at : {size_t{0}, per_frame / 4, per_frame / 2, per_frame - 1}) {
    SCOPED_TRACE("failure at kernel " + std::to_string(at) + " of " + std::to_string(per_frame));
    detector.context().inject_enqueue_failure(at, CL_OUT_OF_RESOURCES);
    try {
      detector.detect(scene());
      ADD_FAILURE() << "no exception";
    } catch (const rt::ClError& error) {
      EXPECT_EQ(error.code(), CL_OUT_OF_RESOURCES);
      EXPECT_NE(std::string(error.what()).find("CL_OUT_OF_RESOURCES"), std::string::npos)
          << error.what();
    }
    EXPECT_TRUE(detector.usable());
    EXPECT_EQ(detection_digest(detector.detect(scene())), expected)
        << "the frame after a failed one differs from a clean run";
  }
}

TEST(DetectorLimits, LostDeviceMakesTheDetectorSayItIsUnusable) {
  Detector detector(tiny_model());
  detector.detect(scene());
  detector.context().inject_enqueue_failure(3, CL_OUT_OF_RESOURCES, /*device_lost=*/true);
  EXPECT_THROW(detector.detect(scene()), rt::ClError);
  EXPECT_FALSE(detector.usable());
  const std::string message = error_of([&] { detector.detect(scene()); });
  EXPECT_NE(message.find("unusable"), std::string::npos) << message;
  EXPECT_NE(message.find("CL_OUT_OF_RESOURCES"), std::string::npos) << message;
  // Another Detector on the same device is unaffected.
  Detector fresh(tiny_model());
  EXPECT_TRUE(fresh.usable());
  EXPECT_NO_THROW(fresh.detect(scene()));
}

void expect_refused_for_memory(rt::Context& context) {
  try {
    Network network(context, tiny_model(), false);
    ADD_FAILURE() << "no exception";
  } catch (const rt::ClError& error) {
    EXPECT_EQ(error.code(), CL_MEM_OBJECT_ALLOCATION_FAILURE);
    const std::string message = error.what();
    EXPECT_NE(message.find("CL_MEM_OBJECT_ALLOCATION_FAILURE"), std::string::npos) << message;
    EXPECT_NE(message.find("device global memory"), std::string::npos) << message;
  }
  // Only the context's shared scratch may outlive the failed construction (it belongs to the
  // context; a Detector's context goes with the Detector).
  EXPECT_EQ(context.live_bytes(), context.scratch_bytes())
      << "buffers of the failed construction still alive";
}

TEST(DetectorLimits, DeviceWithTooLittleMemoryIsRefusedUpFront) {
  // What the model needs in all (weights, then the activations planned in one arena).
  size_t needed = 0, activations = 0;
  {
    rt::Context context(test::context().device());
    const Network network(context, tiny_model(), false);
    needed = context.live_bytes();
    activations = network.device_memory().activations;  // the arena's allocations
  }
  ASSERT_GT(needed, activations);
  rt::DeviceInfo small = test::context().device();
  {
    SCOPED_TRACE("room for everything but the activations: the arena refused as a whole");
    small.global_memory_bytes = needed - activations / 2;
    rt::Context context(small);
    expect_refused_for_memory(context);
    EXPECT_LE(context.allocated_bytes(), needed - activations) << "part of the arena allocated";
  }
  {
    SCOPED_TRACE("1 MB device: refused at the first weights");
    small.global_memory_bytes = 1u << 20;
    rt::Context context(small);
    expect_refused_for_memory(context);
  }
  {
    SCOPED_TRACE("one byte short: refused at the last buffer");
    small.global_memory_bytes = needed - 1;
    rt::Context context(small);
    expect_refused_for_memory(context);
  }
  {
    SCOPED_TRACE("exactly enough");
    small.global_memory_bytes = needed;
    rt::Context context(small);
    EXPECT_NO_THROW(Network(context, tiny_model(), false));
  }
}

TEST(DetectorLimits, BufferLargerThanTheDeviceMaximumIsRefused) {
  rt::DeviceInfo small = test::context().device();
  small.max_allocation_bytes = 1u << 20;
  rt::Context context(small);
  try {
    Network network(context, tiny_model(), false);
    ADD_FAILURE() << "no exception";
  } catch (const rt::ClError& error) {
    EXPECT_EQ(error.code(), CL_INVALID_BUFFER_SIZE) << error.what();
  }
}

TEST(DetectorLimits, FailedKernelBuildThrowsWithTheClNameAndTheLog) {
  // An option the compiler rejects and a define that breaks every kernel's source.
  for (const char* options : {"-cl-no-such-option", "-D__kernel=not_a_qualifier"}) {
    SCOPED_TRACE(options);
    try {
      DetectorOptions detector_options;
      detector_options.extra_build_options = options;
      Detector detector(tiny_model(), detector_options);
      ADD_FAILURE() << "no exception";
    } catch (const rt::ClError& error) {
      const std::string message = error.what();
      EXPECT_TRUE(error.code() == CL_BUILD_PROGRAM_FAILURE ||
                  error.code() == CL_INVALID_BUILD_OPTIONS ||
                  error.code() == CL_INVALID_COMPILER_OPTIONS)
          << message;
      EXPECT_NE(message.find("CL_"), std::string::npos) << message;
      EXPECT_NE(message.find(".cl"), std::string::npos) << "names the kernel file: " << message;
    }
  }
}

TEST(DetectorLimits, TenMillionPointsHitTheVoxelCapAndNothingOverflows) {
  // Points everywhere in the tiny model's range (seeded, deterministic): far more voxels than
  // its cap of 4000, so the training code's rule applies: reading stops at the first point that
  // needs voxel 4001, and every later point is counted as dropped.
  constexpr size_t kPoints = 10'000'000;
  PointCloud cloud;
  cloud.values.resize(kPoints * 4);
  uint64_t state = 12345;
  for (float& v : cloud.values) {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    v = static_cast<float>(state >> 40) / static_cast<float>(1u << 24);  // [0, 1)
  }
  for (size_t i = 0; i < kPoints; ++i) {
    float* p = cloud.values.data() + i * 4;
    p[0] = p[0] * 25.6f, p[1] = p[1] * 25.6f - 12.8f, p[2] = p[2] * 4.0f - 3.0f;
  }
  Detector detector(tiny_model());
  const size_t allocations = detector.device_allocation_count();
  const Detection result = detector.detect(cloud);
  EXPECT_EQ(result.num_voxels, 4000);
  EXPECT_EQ(result.voxelization.points_in, kPoints);
  EXPECT_GT(result.voxelization.dropped_at_voxel_cap, kPoints / 2);
  EXPECT_EQ(result.voxelization.points_kept + result.voxelization.out_of_range +
                result.voxelization.voxel_full + result.voxelization.dropped_at_voxel_cap,
            kPoints);
  EXPECT_EQ(detector.device_allocation_count(), allocations);
  for (const Box& box : result.boxes) EXPECT_TRUE(std::isfinite(box.score));
}

TEST(DetectorLimits, SparseSitesBeyondThePlannedCapacityAreRefusedAndTheDetectorStaysUsable) {
  // 4,000 isolated voxels at odd coordinates on every axis: each reaches 8 sites after the
  // first stride, 32,000 in all, over the planned 4 x max_voxels = 16,000.
  PointCloud cloud;
  for (int z = 1; z < 40; z += 4)
    for (int y = 1; y < 128; y += 4)
      for (int x = 1; x < 128; x += 4)
        cloud.values.insert(
            cloud.values.end(),
            {(static_cast<float>(x) + 0.5f) * 0.2f, (static_cast<float>(y) + 0.5f) * 0.2f - 12.8f,
             (static_cast<float>(z) + 0.5f) * 0.1f - 3.0f, 0.5f});
  Detector detector(tiny_model());
  const uint64_t expected = detection_digest(detector.detect(scene()));
  const std::string message = error_of([&] { detector.detect(cloud); });
  EXPECT_NE(message.find("over the planned capacity of 16000"), std::string::npos) << message;
  EXPECT_TRUE(detector.usable());
  EXPECT_EQ(detection_digest(detector.detect(scene())), expected);
}

TEST(DetectorLimits, EmptyAndOutOfRangeCloudsGiveNoVoxelsAndNoBoxesFromNothing) {
  Detector detector(tiny_model());
  PointCloud empty;
  const Detection none = detector.detect(empty);
  EXPECT_EQ(none.num_voxels, 0);
  PointCloud far;
  far.values = {1e30f, 1e30f, 1e30f, 1.0f, -1e30f, 0.0f, 0.0f, 0.5f, 0.0f, 1e30f, -1e30f, 0.2f};
  const Detection outside = detector.detect(far);
  EXPECT_EQ(outside.num_voxels, 0);
  EXPECT_EQ(outside.voxelization.out_of_range, 3u);
  // No voxels: every cell of the input map is zero, so both frames give identical results.
  EXPECT_EQ(detection_digest(outside), [&] {
    Detection copy = none;
    copy.voxelization = outside.voxelization;
    return detection_digest(copy);
  }());
  // And the detector still works on a real scene afterwards.
  EXPECT_GT(detector.detect(scene()).num_voxels, 0);
}

}  // namespace
}  // namespace cn3d
