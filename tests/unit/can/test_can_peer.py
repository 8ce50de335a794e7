"""Our framing against an independent peer: the ``canopen`` package on its own Bus instance on
the same virtual channel (python-can allows one Notifier per Bus, so each side has its own Bus).

- our SDO client and NMT master against canopen's LocalNode (SDO server + NMT slave);
- canopen's heartbeat producer against our heartbeat consumer;
- canopen as the master against our drive emulator (SDO, NMT, the PDO mapping we install, TPDOs).
"""

from __future__ import annotations

import asyncio
import itertools

import can
import canopen
import pytest
from canopen.objectdictionary import ODVariable
from canopen.objectdictionary.datatypes import UNSIGNED16, UNSIGNED32

from harvestbot.config.models import CanConfig, RobotConfig
from harvestbot.core.clock import SystemClock
from harvestbot.core.errors import DeviceError
from harvestbot.drivers.can import codec, od
from harvestbot.drivers.can.network import CanNetwork
from harvestbot.sim.can_emulator import EmulatedCanHardware

#: canopen's Notifier poll cycle (its 1 s default makes disconnect slow).
CANOPEN_NOTIFIER_CYCLE_S = 0.05
#: A peer answers on a virtual bus within milliseconds; this bounds every wait in these tests.
PEER_WAIT_S = 2.0

_channels = itertools.count()


async def eventually(predicate, bound_s: float = PEER_WAIT_S, poll_s: float = 0.005) -> None:
    """Poll ``predicate`` (the peer runs in canopen's threads) for at most ``bound_s``."""
    for _ in range(int(bound_s / poll_s)):
        if predicate():
            return
        await asyncio.sleep(poll_s)
    raise AssertionError(f"not true within {bound_s} s")


def _channel() -> str:
    return f"peer-{next(_channels)}"


def _variable(name: str, index: int, data_type: int, default: int) -> ODVariable:
    var = ODVariable(name, index, 0)
    var.data_type = data_type
    var.access_type = "rw"
    var.default = default
    return var


@pytest.fixture
def peer_network():
    networks = []

    def connect(channel: str) -> canopen.Network:
        net = canopen.Network()
        net.NOTIFIER_CYCLE = CANOPEN_NOTIFIER_CYCLE_S
        net.connect(interface="virtual", channel=channel)
        networks.append(net)
        return net

    yield connect
    for net in networks:
        net.disconnect()


@pytest.fixture
async def our_network():
    made = []

    async def make(channel: str) -> CanNetwork:
        bus = can.Bus(interface="virtual", channel=channel)
        net = CanNetwork(
            bus,
            SystemClock(),
            CanConfig(
                channel=channel, sdo_timeout_s=0.2, heartbeat_period_s=0.05, heartbeat_timeout_s=0.3
            ),
        )
        await net.start()
        made.append((net, bus))
        return net

    yield make
    for net, bus in made:
        await net.close()
        bus.shutdown()


def _local_node(net: canopen.Network, node_id: int) -> canopen.LocalNode:
    dictionary = canopen.ObjectDictionary()
    dictionary.add_object(_variable("Device type", 0x1000, UNSIGNED32, od.DEVICE_TYPE_402))
    dictionary.add_object(_variable("Producer heartbeat time", 0x1017, UNSIGNED16, 0))
    dictionary.add_object(_variable("Controlword", 0x6040, UNSIGNED16, 0))
    node = canopen.LocalNode(node_id, dictionary)
    net.add_node(node)
    return node


async def test_our_sdo_client_against_canopens_sdo_server(peer_network, our_network):
    channel = _channel()
    peer = _local_node(peer_network(channel), 5)
    net = await our_network(channel)
    net.add_node(5, "arm2", "x")
    data = await net.sdo_read(5, 0x1000, 0)
    assert codec.unpack_value(data, signed=False) == od.DEVICE_TYPE_402
    await net.sdo_write(5, 0x6040, 0, codec.pack_value(0x000F, 2, False))
    assert peer.sdo[0x6040].raw == 0x000F
    with pytest.raises(DeviceError, match=r"arm2\.x: SDO 0x2000:00 aborted") as info:
        await net.sdo_read(5, 0x2000, 0)
    assert info.value.device == "arm2" and info.value.axis == "x"
    with pytest.raises(DeviceError, match="length"):
        await net.sdo_write(5, 0x6040, 0, b"\x01\x02\x03\x04")


async def test_our_nmt_commands_move_canopens_nmt_slave(peer_network, our_network):
    channel = _channel()
    peer = _local_node(peer_network(channel), 6)
    net = await our_network(channel)
    for command, state in (
        (codec.NmtCommand.ENTER_PRE_OPERATIONAL, "PRE-OPERATIONAL"),
        (codec.NmtCommand.START, "OPERATIONAL"),
        (codec.NmtCommand.STOP, "STOPPED"),
    ):
        net.nmt(command, 6)
        await eventually(lambda state=state: peer.nmt.state == state)


async def test_canopens_heartbeat_is_consumed_by_our_network(peer_network, our_network):
    channel = _channel()
    peer = _local_node(peer_network(channel), 7)
    net = await our_network(channel)
    link = net.add_node(7, "station", None)
    peer.nmt.state = "OPERATIONAL"
    peer.nmt.start_heartbeat(20)
    await eventually(lambda: link.state == codec.NmtState.OPERATIONAL)
    assert link.online
    lost: list[int] = []
    net.on_heartbeat_lost(lost.append)
    peer.nmt.stop_heartbeat()
    await eventually(lambda: bool(lost))
    assert lost == [7] and not link.online


async def test_canopen_master_reads_our_emulated_drive_and_the_mapping_we_install(
    peer_network, our_network
):
    channel = _channel()
    config = RobotConfig(can=CanConfig(channel=channel))
    async with EmulatedCanHardware.start(config, SystemClock()) as hw:
        master = peer_network(channel)
        node = master.add_node(1, canopen.ObjectDictionary())
        raw = await asyncio.to_thread(node.sdo.upload, 0x1000, 0)
        assert int.from_bytes(raw, "little") == od.DEVICE_TYPE_402
        # Our network installs the fixed mapping; canopen reads it back, object by object.
        net = await our_network(channel)
        net.add_node(1, "arm1", "x")
        writes = od.pdo_mapping_writes(1)
        for index, sub, data in writes:
            await net.sdo_write(1, index, sub, data)
        # canopen's client hears our acknowledgements on 0x581 too; it drops what is queued when
        # it sends, so wait until its listener thread has queued every one (else a late 0x60
        # answers canopen's first upload).
        await eventually(lambda: node.sdo.responses.qsize() == len(writes))
        count = int.from_bytes(await asyncio.to_thread(node.sdo.upload, 0x1A00, 0), "little")
        entries = [
            int.from_bytes(await asyncio.to_thread(node.sdo.upload, 0x1A00, s), "little")
            for s in range(1, count + 1)
        ]
        assert entries == [0x60410010, 0x60610008, 0x60640020]
        cob = int.from_bytes(await asyncio.to_thread(node.sdo.upload, 0x1800, 1), "little")
        assert cob == 0x181
        # canopen's NMT and SYNC: the drive goes operational and answers SYNC with TPDO1.
        tpdos: list[bytes] = []
        master.subscribe(0x181, lambda can_id, data, ts: tpdos.append(bytes(data)))
        master.nmt.send_command(0x01)
        await asyncio.sleep(0.02)
        master.sync.transmit()
        await eventually(lambda: bool(tpdos))
        statusword, mode, _position = codec.decode_tpdo1(codec.Frame(0x181, tpdos[0]))
        assert codec.state_of(statusword) == codec.Cia402State.SWITCH_ON_DISABLED
        assert mode == 0
        assert hw.drive("arm1", "x").nmt == codec.NmtState.OPERATIONAL
        # An unknown object gets canopen an abort from our SDO server.
        with pytest.raises(canopen.SdoAbortedError) as info:
            await asyncio.to_thread(node.sdo.upload, 0x2345, 0)
        assert info.value.code == 0x06020000
