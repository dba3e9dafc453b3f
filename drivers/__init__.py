"""Signal conditioning: engineering units <-> transducer volts <-> ADC counts.

One generic channel type (:class:`AnalogChannel`); sensors (Kobold SEN-8600, Kuebler D8, a
converter's scaled signals) and digitisers are data in ``profiles/sensors.yaml``, built into
channels by :func:`build_channel` from plain dicts. drivers/ imports only numpy and drivers.*:
no CAN, no plant, no hil, no files.
"""

from drivers.channel import AnalogChannel
from drivers.config import ChannelConfigError, adc_spec, build_channel, build_channels
from drivers.faults import DETECT_CODES, FAULT_KINDS, Fault, moving

__all__ = ["AnalogChannel", "ChannelConfigError", "Fault", "FAULT_KINDS", "DETECT_CODES",
           "build_channel", "build_channels", "adc_spec", "moving"]
