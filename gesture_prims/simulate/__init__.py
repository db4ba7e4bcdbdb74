"""Simulated gestures: subjects performing the paper's eight gestures, seen by a FASTRAK."""

from ._gestures import GESTURE_NAMES, GESTURES, REST, Gesture, KeyPose
from ._performer import Session, Subject, make_subjects, perform
from ._sensors import STATION_NAMES, STATIONS, SensorStream, sensor_stream
from ._write import SimulatedDataset, frame_bytes, simulate_dataset, write_recording

__all__ = [
    "GESTURES",
    "GESTURE_NAMES",
    "REST",
    "STATIONS",
    "STATION_NAMES",
    "Gesture",
    "KeyPose",
    "SensorStream",
    "SimulatedDataset",
    "Session",
    "Subject",
    "frame_bytes",
    "make_subjects",
    "perform",
    "sensor_stream",
    "simulate_dataset",
    "write_recording",
]
