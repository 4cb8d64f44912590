# Problem sets of per-robot problems (mrdiff.scenarios.problem_sets): each robot its own start and goal in
# the paper maze. A split's sets are every kind at every team size, each set's seed derived
# from the split's seed, the kind and the size (mrdiff.scenarios.problem_sets.split_sets). Methods are
# chosen on `validation` only; `test` is planned once, at the end, and reported as first
# obtained. Both seeds were written here before any plan of either split existed.
validation:
  seed: 20261226
  count: 8
  kinds: [random, swap, crossing]
  sizes: [4, 8, 16, 32]
  extra: [{kind: random, n_robots: 64, count: 4}]   # the curve's far end, no target
test:
  seed: 20261227
  count: 20
  kinds: [random, swap, crossing]
  sizes: [4, 8, 16, 32]
  extra: [{kind: random, n_robots: 64, count: 5}]   # the curve's far end, no target
