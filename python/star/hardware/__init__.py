"""The accelerator side: network sizing for a memory budget, int16 quantisation (the NumPy
reference of the C++ core's arithmetic), the emulator's Python face and the C header export."""
