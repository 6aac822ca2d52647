.PHONY: demo test bench
demo:
	bash scripts/demo
test:
	bash scripts/test
bench:
	bash scripts/setup.sh && for b in pipeline run live model app readers yolo; do .venv/bin/python bench/bench_$$b.py || exit 1; done
