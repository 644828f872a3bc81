"""study.memo.Recent: the last few values by key, least recently used out, shared by threads."""

import threading

import pytest

from study.memo import Recent


def test_the_least_recently_used_value_goes_first_and_a_failure_is_not_remembered():
    calls = []
    memo = Recent(2)
    value = lambda k: lambda: calls.append(k) or k * 10  # noqa: E731
    assert memo.get(1, value(1)) == 10 and memo.get(2, value(2)) == 20
    assert memo.get(1, value(1)) == 10  # remembered: 1 is now the most recent
    assert memo.get(3, value(3)) == 30  # 2, the least recently used, goes
    assert len(memo) == 2 and memo.get(1, value(1)) == 10 and calls == [1, 2, 3]
    assert memo.get(2, value(2)) == 20 and calls == [1, 2, 3, 2]

    def fails():
        calls.append("x")
        raise RuntimeError("no value")

    for _ in range(2):
        with pytest.raises(RuntimeError):
            memo.get("bad", fails)
    assert calls[-2:] == ["x", "x"] and len(memo) == 2
    memo.clear()
    assert len(memo) == 0
    with pytest.raises(ValueError):
        Recent(0)


def test_threads_sharing_a_memory_get_their_keys_values_and_it_stays_bounded():
    # many threads over more keys than it keeps: every get returns its key's value (no KeyError from a
    # value forgotten between a check and a read), and the memory never holds more than its size
    memo, errors = Recent(3), []

    def work(offset):
        try:
            for i in range(2000):
                k = (i + offset) % 7
                assert memo.get(k, lambda: k * k) == k * k
                assert len(memo) <= 3
        except BaseException as exc:  # noqa: BLE001 (reported below)
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(n,)) for n in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(memo) <= 3
