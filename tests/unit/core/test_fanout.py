import contextlib

from harvestbot.core.fanout import Fanout


async def test_every_subscriber_gets_every_item_and_a_slow_one_loses_the_oldest():
    fan: Fanout[int] = Fanout(queue_size=3)
    fast, slow = fan.subscribe(), fan.subscribe()
    async with contextlib.aclosing(fast), contextlib.aclosing(slow):
        fan.publish(1)
        assert await anext(fast) == 1
        for i in range(2, 7):
            fan.publish(i)
        assert [await anext(fast) for _ in range(3)] == [4, 5, 6]  # 2, 3 were dropped for it
        assert [await anext(slow) for _ in range(3)] == [4, 5, 6]
    fan.publish(7)  # closed subscriptions are gone: nobody to hand it to
    assert not fan._subscribers
