"""The env runs on any torch device; on a CUDA machine this checks the GPU path (skipped elsewhere)."""
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from cellworld.env import BotEvadeEnv

torch.set_num_threads(1)

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.mark.parametrize("device", DEVICES)
def test_env_on_device_matches_cpu(device):
    env = BotEvadeEnv(num_envs=8, device=device)
    check_env_specs(env, seed=0)
    assert env.world.centres.device.type == device and env.engine.state["prey_xy"].device.type == device
    ref = BotEvadeEnv(num_envs=8)
    for e in (env, ref):
        e.set_seed(1)
    td, td_ref = env.reset(), ref.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(10):
        a = torch.rand(8, 3, generator=g)
        td["action"], td_ref["action"] = a.to(device), a.clone()
        out, td = env.step_and_maybe_reset(td)
        out_ref, td_ref = ref.step_and_maybe_reset(td_ref)
    torch.testing.assert_close(out["next", "prey_pose"].cpu(), out_ref["next", "prey_pose"], atol=1e-5, rtol=0)
    assert env.render(0, width=200).shape == (173, 200, 3)
