# Shortcuts for the README's commands; each does all set-up itself.
.PHONY: showcase test test-slow
showcase:
	bash .ci/setup.sh && .venv/bin/tracer render scenes/showcase.json -o out/showcase.png
test:
	bash .ci/setup.sh && .venv/bin/python -m pytest
test-slow:
	bash .ci/setup.sh && .venv/bin/python -m pytest -m slow
