# Fixed trip sets for the validity of single-robot plans (mrdiff.evaluation.validity.PairSetConfig):
# starts and goals uniform in the free space of the paper maze, 0.5 m from every wall, with a
# geodesic route of 3-60 m. Every lever is tuned on `validation`; `test` is planned once, at
# the end, and reported as first obtained. Both seeds were written here before any plan of
# either set existed.
validation:
  n: 200
  seed: 20261224
  clearance: 0.5
  min_route: 3.0
  max_route: 60.0
test:
  n: 1000
  seed: 20261225
  clearance: 0.5
  min_route: 3.0
  max_route: 60.0
