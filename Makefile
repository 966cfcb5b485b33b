.PHONY: setup test train
setup:
	bash scripts/setup.sh
test: setup
	.venv/bin/python -m pytest -q
train: setup
	.venv/bin/s2r train --env PickCube --rand L2
