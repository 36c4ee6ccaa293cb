"""Many runs: the paper's sweep (planning, execution back-ends, results tables), its figures,
the reproduction report and the demo."""
