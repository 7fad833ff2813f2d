"""Weight transfer: only a set whose every block and whole image check is ever handed out,
and a bad frame costs its block, not the set."""

import numpy as np
import pytest

from agents.config import DDPGConfig
from agents.dense import param_count
from twin.can import protocol
from twin.can.protocol import BLOCK_CHUNKS, INT8_GROUP, Format
from twin.can.weights import (
    WeightReceiver,
    WeightSender,
    WeightSetError,
    block_count,
    chunk_count,
    image_bytes,
    image_params,
    weight_image,
)

N_PARAMS = 100  # 400 bytes as float32: 67 chunks in 5 blocks (16, 16, 16, 16, 3)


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
        elif name == "WeightsBlock":
            accepted = receiver.block(s["Version"], s["Block"], s["Crc32"]) or accepted
        elif name == "WeightsCommit":
            accepted = receiver.commit(s["Version"], s["Crc32"]) or accepted
    return accepted


def transfer(params, fmt=Format.FLOAT32, version=1):
    sender = WeightSender()
    sender.start(version, params, fmt, now_s=0.0)
    return sender, sender.frames(10**6, now_s=0.0)


def position(chunk):
    """Where chunk ``chunk`` stands among a whole transfer's frames (begin, then blocks of 16
    chunks each followed by its WeightsBlock)."""
    return 1 + chunk + chunk // BLOCK_CHUNKS


def answer(sender, receiver, now_s=0.0):
    """The NACKs due, answered by the sender: the frames it sends again."""
    for nack in receiver.nacks(now_s):
        sender.nack(protocol.decode(protocol.encode("WeightsNack", nack))[1])
    return sender.frames(10**6, now_s)


def names(frames):
    return [protocol.decode(f)[0] for f in frames]


@pytest.mark.parametrize("fmt", list(Format))
def test_a_complete_set_arrives_exactly(params, fmt):
    _, frames = transfer(params, fmt)
    chunks = chunk_count(image_bytes(N_PARAMS, fmt))
    assert len(frames) == chunks + block_count(chunks) + 2
    sent = names(frames)
    assert sent[0] == "WeightsBegin" and sent[-1] == "WeightsCommit"
    assert sent[BLOCK_CHUNKS + 1] == "WeightsBlock" and sent[-2] == "WeightsBlock"
    accepted = deliver(frames, WeightReceiver(N_PARAMS))
    expected = {
        Format.FLOAT32: params,
        Format.FLOAT16: params.astype(np.float16).astype(np.float32),
        Format.INT8: int8_reference(params),
    }[fmt]
    assert accepted.version == 1 and accepted.params.dtype == np.float32
    np.testing.assert_array_equal(accepted.params, expected)


def int8_reference(params):
    """What an INT8 image holds, computed one parameter at a time: per group of 32, the
    float16 scale d = max|p|/127 and each parameter d * round(p/d)."""
    held = []
    for start in range(0, len(params), INT8_GROUP):
        group = [float(p) for p in params[start : start + INT8_GROUP]]
        d = float(np.float16(max(abs(p) for p in group) / 127))
        held += [d * max(-127, min(127, round(p / d))) if d else 0.0 for p in group]
    return np.array(held, dtype=np.float32)


@pytest.mark.parametrize("n", [1, INT8_GROUP - 1, INT8_GROUP, INT8_GROUP + 1, N_PARAMS])
def test_an_int8_image_is_one_byte_per_parameter_and_a_scale_per_group(n):
    params = np.random.default_rng(n).normal(scale=0.3, size=n).astype(np.float32)
    params[0] = 0.0
    image = weight_image(params, Format.INT8)
    groups = -(-n // INT8_GROUP)
    assert len(image) == image_bytes(n, Format.INT8) == n + 2 * groups
    held = image_params(image, Format.INT8)
    np.testing.assert_allclose(held, int8_reference(params), rtol=1e-6, atol=1e-9)
    for start in range(0, n, INT8_GROUP):  # off by at most half a step: 0.4 % of the largest
        group = slice(start, start + INT8_GROUP)
        largest = np.abs(params[group]).max()
        assert np.abs(held[group] - params[group]).max() <= largest / 254 * 1.001


def test_an_all_zero_int8_group_is_held_as_zeros():
    params = np.zeros(40, dtype=np.float32)
    params[35] = 1.5
    held = image_params(weight_image(params, Format.INT8), Format.INT8)
    np.testing.assert_array_equal(np.delete(held, 35), 0.0)
    assert held[35] == pytest.approx(1.5, rel=1 / 254)


def test_the_full_actor_is_11862_chunks_as_float32_5931_as_float16_and_3152_as_int8():
    n = param_count(DDPGConfig().actor_sizes)
    assert n == 17_793
    assert image_bytes(n, Format.INT8) == 17_793 + 2 * 557
    sizes = [chunk_count(image_bytes(n, fmt)) for fmt in Format]
    assert sizes == [11_862, 5_931, 3_152]
    assert [block_count(c) for c in sizes] == [742, 371, 197]


def test_a_lost_chunk_costs_only_itself_asked_for_at_its_blocks_check(params):
    sender, frames = transfer(params)
    receiver = WeightReceiver(N_PARAMS)
    lost = {position(3), position(4)}
    assert deliver([f for i, f in enumerate(frames) if i not in lost], receiver) is None
    assert receiver.active_version == 0
    (nack,) = receiver.nacks(now_s=0.0)
    assert nack == {"Version": 1, "Block": 0, "Chunks": 0b11000}
    assert receiver.nacks(now_s=0.05) == []  # not again before nack_period_s
    sender.nack(protocol.decode(protocol.encode("WeightsNack", nack))[1])
    resent = sender.frames(10**6, now_s=0.0)
    assert names(resent) == ["WeightsChunk"] * 2 + ["WeightsBlock", "WeightsCommit"]
    np.testing.assert_array_equal(deliver(resent, receiver).params, params)
    assert sender.counts == {"restarts": 0, "blocks_resent": 1, "chunks_resent": 2}


def test_chunks_may_arrive_after_the_commit(params):
    _, frames = transfer(params)
    receiver = WeightReceiver(N_PARAMS)
    assert deliver(frames[:-2] + frames[-1:], receiver) is None
    assert deliver(frames[-2:-1], receiver).version == 1


def test_a_corrupted_chunk_costs_its_block_not_the_set(params):
    sender, frames = transfer(params)
    frames[position(20)].data[4] ^= 0x10  # a chunk of block 1
    receiver = WeightReceiver(N_PARAMS)
    assert deliver(frames, receiver) is None and receiver.counts["bad_blocks"] == 1
    resent = answer(sender, receiver)
    assert names(resent) == ["WeightsChunk"] * BLOCK_CHUNKS + ["WeightsBlock", "WeightsCommit"]
    assert protocol.decode(resent[0])[1]["Index"] == BLOCK_CHUNKS
    np.testing.assert_array_equal(deliver(resent, receiver).params, params)
    assert sender.counts["restarts"] == 0


def test_a_chunk_number_beyond_the_set_is_discarded_and_its_chunk_asked_for(params):
    sender, frames = transfer(params)
    frames[position(5)].data[1] ^= 0x80  # Index 5 -> 32773, beyond the 67 chunks
    receiver = WeightReceiver(N_PARAMS)
    assert deliver(frames, receiver) is None and receiver.counts["out_of_range"] == 1
    resent = answer(sender, receiver)
    assert names(resent) == ["WeightsChunk", "WeightsBlock", "WeightsCommit"]
    np.testing.assert_array_equal(deliver(resent, receiver).params, params)


def test_a_lost_block_check_is_asked_for_alone_after_the_commit(params):
    sender, frames = transfer(params)
    receiver = WeightReceiver(N_PARAMS)
    check = position(BLOCK_CHUNKS) - 1  # block 0's
    assert deliver(frames[:check] + frames[check + 1 :], receiver) is None
    resent = answer(sender, receiver)
    assert names(resent) == ["WeightsBlock", "WeightsCommit"]
    assert deliver(resent, receiver).version == 1


def test_a_set_failing_the_whole_images_crc_is_asked_for_again_from_the_begin(params):
    sender, frames = transfer(params)
    name, commit = protocol.decode(frames[-1])
    frames[-1] = protocol.encode(name, commit | {"Crc32": commit["Crc32"] ^ 1})
    receiver = WeightReceiver(N_PARAMS)
    with pytest.raises(WeightSetError, match="CRC-32"):
        deliver(frames, receiver)
    assert receiver.active_version == 0
    assert receiver.nacks(now_s=0.0) == [{"Version": 1, "Restart": 1}]
    sender.nack({"Version": 1, "Block": 0, "Chunks": 0, "Restart": 1})
    assert sender.counts["restarts"] == 1 and len(sender.transfer.queue) == len(frames)


def test_a_corrupted_begin_or_commit_fails_its_e2e_check(params):
    _, frames = transfer(params)
    for frame in (frames[0], frames[-1]):
        frame.data[2] ^= 0x01
        with pytest.raises(protocol.FrameError, match="E2E CRC"):
            protocol.decode(frame)


def test_a_set_of_the_wrong_size_is_rejected_with_a_clear_error(params):
    _, frames = transfer(params[:-1])
    receiver = WeightReceiver(N_PARAMS)
    with pytest.raises(WeightSetError, match="has 99 parameters, this actor needs 100"):
        deliver(frames[:1], receiver)
    assert deliver(frames[1:], receiver) is None
    assert receiver.counts["stray_frames"] == len(frames) - 2  # chunks, checks; not the commit
    assert receiver.nacks(now_s=0.0) == []  # the same set again would fail again


@pytest.mark.parametrize("fmt", list(Format))
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_parameters_are_rejected(params, fmt, bad):
    params[7] = bad
    with pytest.raises(WeightSetError, match="non-finite"):
        deliver(transfer(params, fmt)[1], WeightReceiver(N_PARAMS))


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
    assert receiver.nacks(now_s=0.0) == [{"Version": 2, "Block": 0, "Chunks": 0b11111}]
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
