"""Hypothesis fuzzing of the frame decoder (issue 5, failure behaviour).

Properties: random bytes never raise anything but the codec's own error type; a CRC-failing or
truncated frame is never decoded into a value; after valid data resumes, the decoder loses at most
one frame (in practice none) -- it never stays out of sync.
"""

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from teleop_drake.hardware import protocol as p

i16 = st.integers(-32768, 32767)
messages = st.one_of(
    st.builds(lambda d: p.Command(tuple(d)), st.lists(i16, min_size=0, max_size=p.MAX_LINKS)),
    st.builds(p.Enable, st.booleans(), st.integers(0, 65535)),
    st.builds(lambda t, f, imu: p.Sample(t, f, tuple(imu)), st.integers(0, 2**32 - 1), st.integers(0, 255),
              st.lists(st.tuples(i16, i16, i16), max_size=p.MAX_LINKS)),
    st.builds(p.Status, st.integers(0, 255), st.integers(0, 255), st.integers(0, 65535),
              st.integers(0, 2**32 - 1)),
)
# garbage that is rich in start markers and plausible length bytes, so false frames are common
garbage = st.lists(st.one_of(st.binary(max_size=8), st.just(p.SYNC), st.just(p.SYNC + bytes([p.MAX_PAYLOAD])),
                             st.sampled_from([b"\xA5", b"\x5A", b"\xFF"])), max_size=12).map(b"".join)

SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(st.binary(max_size=200))
def test_decode_frame_raises_only_protocol_errors(data):
    try:
        p.decode_frame(data)
    except p.ProtocolError:
        pass


@SETTINGS
@given(st.lists(st.binary(max_size=64), max_size=10))
def test_stream_decoder_never_raises_and_stays_bounded(chunks):
    dec = p.FrameDecoder()
    for chunk in chunks:
        for seq, msg in dec.feed(chunk):
            assert isinstance(msg, (p.Command, p.Enable, p.Sample, p.Status))
            assert 0 <= seq <= 255
        assert dec.pending() < p.MAX_FRAME


@SETTINGS
@given(messages, st.integers(0, 255))
def test_roundtrip(msg, seq):
    frame = p.encode(msg, seq)
    assert p.decode_frame(frame) == (seq, msg)
    assert p.FrameDecoder().feed(frame) == [(seq, msg)]


@SETTINGS
@given(garbage, st.lists(st.tuples(messages, st.integers(0, 255)), min_size=1, max_size=6),
       st.integers(1, 40))
def test_resync_after_garbage(noise, msgs, chunk):
    """garbage + valid frames: every valid frame after the first is decoded, in order.

    A false start marker in the garbage can make the decoder wait for up to one maximal frame
    (MAX_FRAME bytes) before it rejects the candidate and rescans; the frames in that window are
    delayed, not lost.  So the stream ends with a tail of MAX_FRAME bytes of valid frames.
    """
    tail = [(p.Sample(i, 0, ((1, 2, 3), (4, 5, 6))), 200 + i) for i in range(2)]
    assert sum(len(p.encode(m, s)) for m, s in tail) >= p.MAX_FRAME
    sent = msgs + tail
    data = noise + b"".join(p.encode(m, s) for m, s in sent)
    dec = p.FrameDecoder()
    out = []
    for i in range(0, len(data), chunk):
        out += dec.feed(data[i:i + chunk])
    expected = [(s, m) for m, s in sent]
    # only the first valid frame may be lost (if the garbage forged a CRC-valid frame over it);
    # whatever precedes the valid frames is at most one forged frame
    assert out[-(len(expected) - 1):] == expected[1:]
    assert len(out) <= len(expected) + 1


@SETTINGS
@given(st.lists(st.tuples(messages, st.integers(0, 255)), min_size=1, max_size=5), st.data())
def test_corrupted_frames_never_decode(msgs, data):
    """Truncate or corrupt one frame in a stream: it is skipped, the others all arrive."""
    frames = [p.encode(m, s) for m, s in msgs]
    k = data.draw(st.integers(0, len(frames) - 1))
    bad = bytearray(frames[k])
    if data.draw(st.booleans()):
        bad = bad[:data.draw(st.integers(0, len(bad) - 1))]           # truncated
    else:
        i = data.draw(st.integers(3, len(bad) - 1))                    # corrupted after the length byte
        bad[i] ^= data.draw(st.integers(1, 255))
    tail = [(p.Sample(i, 0, ((1, 2, 3), (4, 5, 6))), 200 + i) for i in range(2)]  # >= MAX_FRAME bytes
    rest = b"".join(frames[k + 1:]) + b"".join(p.encode(m, s) for m, s in tail)
    # a frame cut just before bytes equal to what follows it is, byte for byte, the whole frame again
    # (e.g. its last byte equals the next frame's start byte): no decoder can tell, so no claim there
    assume(not (len(bad) < len(frames[k]) and rest.startswith(bytes(frames[k][len(bad):]))))
    stream = b"".join(frames[:k]) + bytes(bad) + rest
    dec = p.FrameDecoder()
    out = dec.feed(stream)
    expected = [(s, m) for j, (m, s) in enumerate(msgs) if j != k] + [(s, m) for m, s in tail]
    assert out == expected
