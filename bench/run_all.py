"""Run every benchmark; results go to docs/bench/*.md (bench_global alone takes ~25 min)."""

import bench_dynamics
import bench_global
import bench_multistart
import bench_planners

if __name__ == "__main__":
    bench_dynamics.main()
    bench_planners.main()
    bench_multistart.main()
    bench_global.main()
