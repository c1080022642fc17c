"""The harness side of the policy protocol against a fake policy (scripts/robot/protocol.py).

    python3 -m unittest scripts/robot/test_protocol.py
"""

import io
import os
import sys
import unittest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import protocol  # noqa: E402

FAKE = [sys.executable, os.path.join(os.path.dirname(os.path.abspath(__file__)), "protocol.py"), "--fake-policy"]


class Protocol(unittest.TestCase):
    def test_frames_round_trip(self):
        buf = io.BytesIO()
        header, payload = protocol.step_frame(3, [1.0, 2.0], {"cam": (1, 2, bytes(range(6)))})
        protocol.write_frame(buf, header, payload)
        protocol.write_frame(buf, {"type": "close"})
        buf.seek(0)
        got, data = protocol.read_frame(buf)
        self.assertEqual(got["images"], [{"name": "cam", "height": 1, "width": 2, "offset": 0}])
        self.assertEqual(data, bytes(range(6)))
        self.assertEqual(protocol.read_frame(buf)[0], {"type": "close"})
        self.assertIsNone(protocol.read_frame(buf))

    def test_a_truncated_frame_is_an_error(self):
        buf = io.BytesIO()
        protocol.write_frame(buf, {"type": "ack"})
        with self.assertRaises(protocol.ProtocolError):
            protocol.read_frame(io.BytesIO(buf.getvalue()[:-2]))

    def test_a_session_with_the_fake_policy(self):
        p = protocol.PolicyProcess(FAKE, "metaworld", 4, 5, {"rgb_static": (2, 2)})
        self.assertEqual(p.name, "fake")
        p.reset("push the puck", "push")
        a = p.step(0, [1, 2, 3, 4, 5], {"rgb_static": (2, 2, bytes([6] * 12))})
        self.assertEqual(a, [7.0, 2.0, 3.0, 4.0])
        self.assertEqual(p.close(), 0)

    def test_a_refusal_is_raised_with_its_message(self):
        p = protocol.PolicyProcess(FAKE, "metaworld", 4, 5, {})
        with self.assertRaises(protocol.ProtocolError) as e:
            p._call({"type": "bogus"}, b"", "ack")
        self.assertIn("unexpected bogus", str(e.exception))
        p.close()


if __name__ == "__main__":
    unittest.main()
