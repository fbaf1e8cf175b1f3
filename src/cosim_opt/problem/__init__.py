"""The design problem: the study, its checks, roads, metrics, records and the evaluator that turns a design into objectives."""
