"""The ``mavlink`` backend's options (``[env] backend_options``): where the simulator is,
which conventions it speaks, and how the client meets it (docs/competition.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .link import (
    CLIENT_PORT,
    RATES_RAD_S_FLAG,
    SIM_RESET_COMMAND,
    SIMULATOR_PORT,
    parse_address,
    same_endpoint,
)


class MavlinkOptions(BaseModel):
    """``[env] backend_options`` of the ``mavlink`` backend (``--backend-option KEY=VALUE``).

    The defaults follow the competition's official example client (second-hand, docs/
    competition.md): listen on the client port 14550 for the simulator's HEARTBEAT, arm,
    SIM_RESET 31000, rates in rad/s (type_mask flag 16)."""

    model_config = ConfigDict(extra="forbid")

    address: str = Field(
        f"udp:127.0.0.1:{SIMULATOR_PORT}", description="The simulator's MAVLink address, "
        "udp:HOST:PORT (the competition simulator's own port is 14560). Listening, the "
        "client answers whoever sent the HEARTBEAT; send_first=true sends here first.")
    listen: str = Field(
        f"udp:0.0.0.0:{CLIENT_PORT}", description="Local udp:HOST:PORT the client receives "
        "on: the simulator streams to its client port (14550) unprompted. Port 0 (any free "
        "one) only with send_first=true.")
    send_first: bool = Field(
        False, description="Send a HEARTBEAT to address first instead of waiting for the "
        "simulator's (a peer that answers whoever it hears, e.g. `icarus sim-server` on a "
        "private port).")
    lockstep: bool | Literal["auto"] = Field(
        "auto", description="true: require the lockstep handshake (icarus sim-server "
        "--lockstep); false: the wall clock; auto: lockstep if the peer accepts it.")
    rate_flag: int = Field(
        RATES_RAD_S_FLAG, ge=0, le=255, description="Bits OR-ed into SET_ATTITUDE_TARGET's "
        "type_mask besides ATTITUDE_IGNORE: 16 is the teams' flag for rates in rad/s "
        "(second-hand); 0 for a standard MAVLink peer.")
    roll_sign: Literal[-1, 1] = Field(
        1, description="Sign of the roll rate sent, relative to body FRD (second-hand sources "
        "disagree; `icarus probe` measures it).")
    pitch_sign: Literal[-1, 1] = Field(1, description="Sign of the pitch rate sent (FRD).")
    yaw_sign: Literal[-1, 1] = Field(1, description="Sign of the yaw rate sent (FRD).")
    rate_scale: tuple[float, float, float] = Field(
        (1.0, 1.0, 1.0), description="The simulator's achieved rate per commanded rate, roll, "
        "pitch, yaw (`icarus probe` measures it); commands are divided by it.")
    hover_throttle: float | None = Field(
        None, gt=0, lt=1, description="The simulator's hover throttle: a power throttle curve "
        "through it (icarus.bridge.throttle); default: linear.")
    throttle_table: list[tuple[float, float]] | None = Field(
        None, description="The simulator's throttle curve as [throttle, thrust fraction] "
        "points (instead of hover_throttle).")
    arm: bool = Field(
        True, description="Arm (MAV_CMD_COMPONENT_ARM_DISARM) and re-arm every 0.4 s until "
        "the HEARTBEAT says armed, as the official example does.")
    system: int = Field(1, ge=0, le=255, description="The simulator's MAVLink system id.")
    component: int = Field(1, ge=0, le=255, description="The simulator's component id.")
    connect_timeout: float = Field(5.0, gt=0, description="s to wait for the first HEARTBEAT.")
    request_timeout: float = Field(2.0, gt=0,
                                   description="s to wait for the answer to a step or reset.")
    telemetry_timeout: float = Field(
        0.5, gt=0, description="Wall clock: telemetry silent (or non-finite) this long is a "
        "lost link, s.")
    heartbeat_grace: float = Field(
        0.5, gt=0, description="Wall clock: a HEARTBEAT overdue by this long (past the "
        "peer's own interval) is a lost link, s.")
    reset: Literal["auto", "teleport", "sim_reset"] = Field(
        "auto", description="teleport: ICARUS's set-state packet (icarus sim-server without "
        "--strict); sim_reset: the simulator's own reset command, then wait for the new race "
        "to start; auto: teleport if the peer offers it.")
    sim_reset_command: int = Field(
        SIM_RESET_COMMAND, ge=0, le=65535,
        description="COMMAND_LONG id of the simulator's reset (teams' copies of the official "
        "example: 31000).")
    settle_timeout: float = Field(
        10.0, gt=0, description="s to wait for a sim_reset to settle and its race to start.")
    camera_listen: str = Field(
        "udp:0.0.0.0:5600", description="Local udp:HOST:PORT of the camera stream (the "
        "official example's 5600); opened for a pilot of the deployable observation, which "
        "then flies on the frames and the IMU, no pose (icarus.bridge.camera).")
    race_once: bool = Field(
        False, description="Reset the simulator once (the first reset) and never again: "
        "`icarus fly` flies one race (a later reset would restart the race just flown).")

    @field_validator("address", "listen", "camera_listen")
    @classmethod
    def _address(cls, value: str) -> str:
        parse_address(value)  # one line naming the value if it is not udp:HOST:PORT
        return value

    @model_validator(mode="after")
    def _endpoints(self) -> MavlinkOptions:
        listen, address = parse_address(self.listen, "listen"), parse_address(self.address)
        if same_endpoint(listen, address):
            raise ValueError(
                f"listen {self.listen} is the simulator's address {self.address}: the client "
                "would hear its own messages; listen on the client port (udp:0.0.0.0:14550) "
                "and give the simulator's port (14560) as the address")
        if listen[1] == 0 and not self.send_first:
            raise ValueError(f"listen {self.listen}: a simulator cannot stream to an "
                             "ephemeral port; give a fixed port or set send_first=true")
        if any(not (0.05 <= abs(g) <= 20) for g in self.rate_scale):
            raise ValueError(f"rate_scale {self.rate_scale}: each is the measured "
                             "rate per commanded rate, 0.05-20 in size")
        return self
