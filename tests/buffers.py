"""Buffers for the replay tests, built as the configs build them: ``WindowReplayBuffer(storage=, sampler=,
transform=)`` (``replay.window_buffer``), every option left to the sampler's own signature."""
from replay import NegativeRewardAmplifier, PrioritizedWindowSampler, TISBSampler, WindowSampler, window_buffer


def uniform_buffer(capacity, batch_size, slice_len=3, device="cpu", seed=None, **options):
    return window_buffer(WindowSampler(slice_len, **options), capacity, batch_size, device, seed)


def per_buffer(capacity, batch_size, slice_len=1, device="cpu", seed=None, beta_steps=100_000, **options):
    return window_buffer(PrioritizedWindowSampler(slice_len, beta_steps=beta_steps, **options), capacity, batch_size,
                         device, seed)


def tisb_buffer(capacity, batch_size, slice_len=3, device="cpu", seed=None, amplification=None, amplified_key=None,
                **options):
    """TISB's sampler, and its amplifier when ``amplification`` is given."""
    amp = None if amplification is None else NegativeRewardAmplifier(amplification, out_key=amplified_key)
    return window_buffer(TISBSampler(slice_len=slice_len, **options), capacity, batch_size, device, seed, amp)
