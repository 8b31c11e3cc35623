"""``python -m llm_agent``: the LLM agent drives the mouse (see :mod:`llm_agent.run`). Run as ``__main__`` so that
Hydra finds ``conf/`` beside the package, as for every other app."""
import runpy

runpy.run_module("llm_agent.run", run_name="__main__", alter_sys=True)
