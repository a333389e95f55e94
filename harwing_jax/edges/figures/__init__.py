"""The figures of the command line and the report: Matplotlib Figure objects built from
plain arrays and result dicts (no pyplot, no JAX), one module per kind of figure, each with
its ``save_*`` writer."""
