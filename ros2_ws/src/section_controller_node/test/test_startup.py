"""A restarted section asks the chip for its heater's voltage again when no answer comes."""

from types import SimpleNamespace

from rclpy.task import Future

from section_controller_node import startup


class FakeNode:
    """Just what ``after_chip_voltage`` uses: a client, a timer, a logger."""

    def __init__(self, answer_from_call):
        self.calls, self.removed, self.warnings = [], [], []
        self.answer_from_call = answer_from_call
        self.tick = None
        node = self

        class Client:
            def service_is_ready(self):
                return True

            def call_async(self, request):
                future = Future()
                node.calls.append(future)
                if len(node.calls) >= node.answer_from_call:
                    future.set_result(SimpleNamespace(success=True, sample=10,
                                                      voltages_v=[3.5], message=''))
                return future

            def remove_pending_request(self, future):
                node.removed.append(future)

        self.client = Client()

    def create_client(self, *args):
        return self.client

    def destroy_client(self, client):
        pass

    def destroy_timer(self, timer):
        pass

    def create_timer(self, period, callback, clock=None):
        self.tick = callback
        return SimpleNamespace(cancel=lambda: None)

    def get_logger(self):
        return SimpleNamespace(warning=self.warnings.append)


def _run(node, monkeypatch, seconds):
    now = [0.0]
    monkeypatch.setattr(startup.time, 'monotonic', lambda: now[0])
    got = []
    startup.after_chip_voltage(node, 'mzi_c0_r0_phi', 30.0, got.append)
    while not got and now[0] < seconds:
        node.tick()
        now[0] += startup.POLL_S
    return got, now[0]


def test_an_unanswered_request_is_sent_again(monkeypatch):
    node = FakeNode(answer_from_call=2)     # the first response is lost
    got, when = _run(node, monkeypatch, 60.0)
    assert got == [3.5] and len(node.calls) == 2 and node.removed == [node.calls[0]]
    assert startup.RESEND_S <= when < startup.RESEND_S + 1.0
    assert node.warnings == []


def test_no_answer_at_all_gives_up_at_the_timeout(monkeypatch):
    node = FakeNode(answer_from_call=10 ** 6)
    got, when = _run(node, monkeypatch, 60.0)
    assert got == [None] and 30.0 <= when < 31.0
    assert len(node.calls) >= 30.0 / startup.RESEND_S - 1    # one every RESEND_S
    assert 'gave nothing within 30 s' in node.warnings[0]
