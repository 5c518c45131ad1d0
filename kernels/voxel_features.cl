// Voxel feature encoding: the mean of the kept points' features of each voxel (spec §1; the
// training code's HardSimpleVFE). Points arrive voxel-major, padded: points[v][slot][feature],
// exactly the training code's `voxels` tensor, so the mean needs no index indirection.
#include "common.cl"

#ifndef MAX_POINTS_PER_VOXEL
#define MAX_POINTS_PER_VOXEL 5
#endif
#ifndef NUM_POINT_FEATURES
#define NUM_POINT_FEATURES 4
#endif

// One work-item per voxel. Sums in slot order, then divides: the same float operations, in the
// same order, as the host reference, so results are reproducible across runs and devices with
// IEEE division.
__kernel void voxel_mean_features(__global const float* points, __global const int* counts,
                                  const int num_voxels, __global float* features) {
  const int v = (int)get_global_id(0);
  if (v >= num_voxels) return;
  const int count = counts[v];
  __global const float* voxel = points + (size_t)v * MAX_POINTS_PER_VOXEL * NUM_POINT_FEATURES;
  for (int f = 0; f < NUM_POINT_FEATURES; ++f) {
    float sum = 0.0f;
    for (int i = 0; i < count; ++i) sum += voxel[i * NUM_POINT_FEATURES + f];
    features[(size_t)v * NUM_POINT_FEATURES + f] = sum / (float)count;
  }
}
