"""The paper's experiments, run and judged claim by claim."""
