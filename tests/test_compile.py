"""``compile_engine=True`` (torch.compile of the model step) follows the eager engine."""
import torch

from cellworld.env import BotEvadeEnv

torch.set_num_threads(1)


def test_compiled_engine_matches_eager():
    envs = [BotEvadeEnv(num_envs=4, compile_engine=c) for c in (False, True)]
    tds = []
    for env in envs:
        env.set_seed(2)
        tds.append(env.reset())
    g = torch.Generator().manual_seed(0)
    for _ in range(15):
        action = torch.rand(4, 3, generator=g)
        outs = []
        for i, env in enumerate(envs):
            tds[i]["action"] = action.clone()
            out, tds[i] = env.step_and_maybe_reset(tds[i])
            outs.append(out["next"])
        torch.testing.assert_close(outs[0]["prey_pose"], outs[1]["prey_pose"], atol=1e-5, rtol=0)
        torch.testing.assert_close(outs[0]["predator_pose"], outs[1]["predator_pose"], atol=1e-5, rtol=0)
        assert torch.equal(outs[0]["puff_count"], outs[1]["puff_count"])
