"""Run every benchmark; results go to docs/bench/*.md (bench_global alone takes ~25 min,
bench_springs and bench_vsa ~5 min each)."""

import bench_backends
import bench_batch
import bench_banded
import bench_boundary
import bench_boxes
import bench_dynamics
import bench_global
import bench_multistart
import bench_planners
import bench_replan
import bench_robustness
import bench_springs
import bench_vsa

if __name__ == "__main__":
    bench_dynamics.main()
    bench_planners.main()
    bench_banded.main()
    bench_boundary.main()
    bench_replan.main()
    bench_robustness.main()
    bench_backends.main()
    bench_batch.main()
    bench_multistart.main()
    bench_springs.main()
    bench_vsa.main()
    bench_boxes.main()
    bench_global.main()
