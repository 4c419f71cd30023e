"""Run every benchmark; results go to docs/bench/*.md."""

import bench_dynamics
import bench_multistart
import bench_planners

if __name__ == "__main__":
    bench_dynamics.main()
    bench_planners.main()
    bench_multistart.main()
