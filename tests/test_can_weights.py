"""Weight transfer: only a complete set with a matching CRC-32 is ever handed out."""

import numpy as np
import pytest

from agents.config import DDPGConfig
from agents.dense import param_count
from twin.can import protocol
from twin.can.protocol import Format
from twin.can.weights import WeightReceiver, WeightSender, WeightSetError, chunk_count

N_PARAMS = 100  # 400 bytes as float32: 67 chunks


@pytest.fixture
def params():
    return np.random.default_rng(0).normal(size=N_PARAMS).astype(np.float32)


def deliver(frames, receiver, now_s=0.0):
    """Hand frames to the receiver as the DSP does; return the set it switches to, if any."""
    accepted = None
    for frame in frames:
        name, s = protocol.decode(frame)
        if name == "WeightsBegin":
            receiver.begin(s["Version"], s["Params"], s["Format"], now_s)
        elif name == "WeightsChunk":
            accepted = receiver.chunk(s["Index"], s["Data"]) or accepted
        elif name == "WeightsCommit":
            accepted = receiver.commit(s["Version"], s["Crc32"]) or accepted
    return accepted


def transfer(params, fmt=Format.FLOAT32, version=1):
    sender = WeightSender()
    sender.start(version, params, fmt, now_s=0.0)
    return sender, sender.frames(10**6, now_s=0.0)


@pytest.mark.parametrize("fmt", list(Format))
def test_a_complete_set_arrives_exactly(params, fmt):
    _, frames = transfer(params, fmt)
    assert len(frames) == chunk_count(N_PARAMS * (4 if fmt is Format.FLOAT32 else 2)) + 2
    accepted = deliver(frames, WeightReceiver(N_PARAMS))
    expected = params if fmt is Format.FLOAT32 else params.astype(np.float16).astype(np.float32)
    assert accepted.version == 1 and accepted.params.dtype == np.float32
    np.testing.assert_array_equal(accepted.params, expected)


def test_the_full_actor_is_11862_chunks_as_float32_and_5931_as_float16():
    n = param_count(DDPGConfig().actor_sizes)
    assert n == 17_793
    assert chunk_count(4 * n) == 11_862 and chunk_count(2 * n) == 5_931


def test_a_set_missing_a_chunk_is_never_handed_out_and_the_chunk_is_asked_for(params):
    sender, frames = transfer(params)
    receiver = WeightReceiver(N_PARAMS)
    assert deliver(frames[:4] + frames[6:], receiver) is None  # chunks 3 and 4 lost
    assert receiver.active_version == 0
    (nack,) = receiver.nacks(now_s=0.0)
    assert nack == {"Version": 1, "Index": 3, "Count": 2}
    assert receiver.nacks(now_s=0.05) == []  # not again before nack_period_s
    sender.nack(**{k.lower(): v for k, v in nack.items()})
    resent = sender.frames(10**6, now_s=0.0)
    assert [protocol.decode(f)[0] for f in resent] == ["WeightsChunk"] * 2 + ["WeightsCommit"]
    np.testing.assert_array_equal(deliver(resent, receiver).params, params)


def test_chunks_may_arrive_after_the_commit(params):
    _, frames = transfer(params)
    receiver = WeightReceiver(N_PARAMS)
    assert deliver(frames[:-2] + frames[-1:], receiver) is None
    assert deliver(frames[-2:-1], receiver).version == 1


def test_a_corrupted_chunk_fails_the_crc_and_the_whole_set_is_asked_for_again(params):
    _, frames = transfer(params)
    frames[5].data[4] ^= 0x10
    receiver = WeightReceiver(N_PARAMS)
    with pytest.raises(WeightSetError, match="CRC-32"):
        deliver(frames, receiver)
    assert receiver.active_version == 0
    assert receiver.nacks(now_s=0.0) == [{"Version": 1, "Index": 0, "Count": 0}]


def test_a_set_of_the_wrong_size_is_rejected_with_a_clear_error(params):
    _, frames = transfer(params[:-1])
    receiver = WeightReceiver(N_PARAMS)
    with pytest.raises(WeightSetError, match="has 99 parameters, this actor needs 100"):
        deliver(frames[:1], receiver)
    assert deliver(frames[1:], receiver) is None
    assert receiver.stray_frames == len(frames) - 2  # the chunks; its commit is known
    assert receiver.nacks(now_s=0.0) == []  # the same set again would fail again


def test_non_finite_parameters_are_rejected(params):
    params[7] = np.nan
    with pytest.raises(WeightSetError, match="non-finite"):
        deliver(transfer(params)[1], WeightReceiver(N_PARAMS))


def test_a_repeated_begin_keeps_the_chunks_already_in(params):
    _, frames = transfer(params)
    receiver = WeightReceiver(N_PARAMS)
    deliver(frames[:10], receiver)
    assert deliver(frames[:1] + frames[10:], receiver).version == 1


def test_a_new_begin_drops_the_unfinished_set(params):
    _, old = transfer(params, version=1)
    _, new = transfer(params * 2, version=2)
    receiver = WeightReceiver(N_PARAMS)
    deliver(old[:-1], receiver)  # set 1 complete but for its commit
    assert deliver(new[:1] + new[6:], receiver) is None  # chunks 0-4 of set 2 missing
    assert receiver.nacks(now_s=0.0) == [{"Version": 2, "Index": 0, "Count": 5}]
    assert deliver(old[-1:], receiver) is None  # set 1's commit comes too late
    assert receiver.active_version == 0


def test_the_sender_repeats_the_commit_without_an_answer_and_finishes_on_the_dsp_report(params):
    sender, _ = transfer(params)
    assert sender.frames(10, now_s=0.1) == []
    (commit,) = sender.frames(10, now_s=0.1 + sender.ack_timeout_s)
    assert protocol.decode(commit)[0] == "WeightsCommit"
    assert sender.done(version=2) is None and sender.transfer is not None
    assert sender.done(version=1).version == 1 and sender.transfer is None


def test_the_sender_paces_to_its_budget(params):
    sender = WeightSender()
    sender.start(1, params, Format.FLOAT32, now_s=0.0)
    assert len(sender.frames(5, now_s=0.0)) == 5
    assert protocol.decode(sender.frames(1, now_s=0.0)[0])[1]["Index"] == 4
