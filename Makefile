.PHONY: demo test bench
demo:
	bash scripts/demo
test:
	bash scripts/test
bench:
	bash scripts/setup.sh && .venv/bin/python bench/bench_pipeline.py
