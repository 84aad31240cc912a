# The two commands of the README are `make run` and `make test`; both set everything up first.
.PHONY: setup run test bench circle lint

setup:
	@bash scripts/setup.sh

run: setup
	@.venv/bin/hydroarm-experiments

circle: setup
	@.venv/bin/hydroarm-circle

# ruff (the project's rules, the rclpy ban included) and mypy over the ROS-free packages
# (pyproject.toml says which); .ci/run runs it before the tests.
lint: setup
	@.venv/bin/ruff check .
	@.venv/bin/mypy

test: setup
	@ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python -m pytest -q test

bench: setup
	@.venv/bin/python -m bench

# docs/nodes.md's parameter tables from the nodes' schema config/parameters.yaml
# (test/nodes/test_parameters.py fails while they differ).
.PHONY: params-doc
params-doc: setup
	@.venv/bin/python scripts/node_parameters_doc.py
