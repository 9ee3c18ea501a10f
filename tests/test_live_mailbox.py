"""The mailbox between the Foxglove SDK's threads and the thread that owns the state (twin/io/live/mailbox.py)."""

from __future__ import annotations

import threading
import time

import pytest

from twin.io.live.mailbox import Mailbox, MailboxClosed


def test_calls_and_posts_run_in_the_owners_thread_in_order():
    box, ran = Mailbox(), []
    owner = threading.current_thread()

    def sdk():
        box.post(lambda: ran.append(("posted", threading.current_thread() is owner)))
        ran.append(("answer", box.call(lambda: threading.current_thread() is owner)))

    t = threading.Thread(target=sdk)
    t.start()
    while t.is_alive():
        box.run_pending()
        time.sleep(0.001)
    assert ran == [("posted", True), ("answer", True)]      # the post ran first, in the owner's thread


def test_a_post_from_a_thread_holding_a_lock_the_owner_needs_does_not_stall_either():
    """The SDK subscribes holding its own lock, which the owner needs to publish: a call there stalls
    both for the call's timeout (the vehicle froze 2 s and lost the subscription); a post does not."""
    box, sdk_lock, ran = Mailbox(), threading.Lock(), []
    took = {}

    def subscribe(wait_for_owner: bool):
        with sdk_lock:
            start = time.monotonic()
            try:
                if wait_for_owner:
                    box.call(lambda: ran.append("call"), timeout_s=0.3)
                else:
                    box.post(lambda: ran.append("post"))
            except MailboxClosed:
                pass
            took[wait_for_owner] = time.monotonic() - start

    for wait_for_owner in (False, True):
        t = threading.Thread(target=subscribe, args=(wait_for_owner,))
        t.start()
        time.sleep(0.05)
        with sdk_lock:              # the owner publishing: it needs the SDK's lock first
            box.run_pending()
        t.join()
    assert took[False] < 0.05 and ran == ["post"]           # posted and carried out after the lock
    assert took[True] >= 0.3                                # the call waited out its timeout, and was dropped


def test_after_close_a_post_is_dropped_and_a_call_refused():
    box, ran = Mailbox(), []
    box.close("the vehicle has stopped")
    box.post(lambda: ran.append(1))
    assert box.run_pending() == 0 and ran == []
    with pytest.raises(MailboxClosed, match="stopped"):
        box.call(lambda: 1)


def test_what_a_posted_request_raises_is_raised_in_the_owners_thread_not_lost():
    box = Mailbox()
    box.post(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        box.run_pending()
