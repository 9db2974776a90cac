# Conveniences over scripts/ (make itself comes with build-essential, which scripts/deps.sh
# installs: on a fresh machine run ./scripts/demo or ./scripts/test first, or ./scripts/deps.sh).
.PHONY: deps demo test

# Install the Debian, Python and Rust packages that are missing.
deps:
	./scripts/deps.sh

# deps, then cargo run --release -- demo pre-align
demo:
	./scripts/demo

# deps, then cargo test --workspace
test:
	./scripts/test
