// PCL's NormalDistributionsTransform on one scan pair, for benchmarks/register.py (built only with --with-pcl).
//
// usage: register_pcl TARGET.pcd SOURCE.pcd RESOLUTION LEAF STEP EPSILON MAX_ITERATIONS RUNS
// The source is voxel-downsampled (pcl::VoxelGrid, LEAF m; centroids); the target is used as read. The voxel
// map is built by setInputTarget (timed as build_ms), then align() from identity runs RUNS times, each timed
// alone (align_ms). Prints one JSON line: points, build_ms, align_ms [RUNS], iterations, converged, transform
// (16 numbers, row-major, target <- source).
#include <pcl/filters/voxel_grid.h>
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>
#include <pcl/registration/ndt.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

static double ms_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
}

int main(int argc, char** argv) {
  if (argc != 9) {
    std::fprintf(stderr, "usage: %s TARGET.pcd SOURCE.pcd RESOLUTION LEAF STEP EPSILON MAX_ITERATIONS RUNS\n", argv[0]);
    return 2;
  }
  Cloud::Ptr target(new Cloud), source(new Cloud), filtered(new Cloud), output(new Cloud);
  if (pcl::io::loadPCDFile(argv[1], *target) != 0 || pcl::io::loadPCDFile(argv[2], *source) != 0) {
    std::fprintf(stderr, "cannot read %s or %s\n", argv[1], argv[2]);
    return 2;
  }
  const double resolution = std::atof(argv[3]), leaf = std::atof(argv[4]);
  const double step = std::atof(argv[5]), epsilon = std::atof(argv[6]);
  const int max_iterations = std::atoi(argv[7]), runs = std::atoi(argv[8]);

  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setLeafSize(leaf, leaf, leaf);
  grid.setInputCloud(source);
  grid.filter(*filtered);

  pcl::NormalDistributionsTransform<pcl::PointXYZ, pcl::PointXYZ> ndt;
  ndt.setResolution(resolution);
  ndt.setStepSize(step);
  ndt.setTransformationEpsilon(epsilon);
  ndt.setMaximumIterations(max_iterations);
  auto start = std::chrono::steady_clock::now();
  ndt.setInputTarget(target);  // builds the voxel grid and its kd-tree
  const double build_ms = ms_since(start);
  ndt.setInputSource(filtered);

  std::vector<double> align_ms;
  for (int i = 0; i < runs; ++i) {
    start = std::chrono::steady_clock::now();
    ndt.align(*output, Eigen::Matrix4f::Identity());
    align_ms.push_back(ms_since(start));
  }
  const Eigen::Matrix4f t = ndt.getFinalTransformation();
  std::printf("{\"points\": %zu, \"build_ms\": %.3f, \"align_ms\": [", filtered->size(), build_ms);
  for (int i = 0; i < runs; ++i) std::printf("%s%.3f", i ? ", " : "", align_ms[i]);
  std::printf("], \"iterations\": %d, \"converged\": %s, \"transform\": [", ndt.getFinalNumIteration(),
              ndt.hasConverged() ? "true" : "false");
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) std::printf("%s%.9g", r || c ? ", " : "", t(r, c));
  std::printf("]}\n");
  return 0;
}
