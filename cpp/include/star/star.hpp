// Umbrella header: everything an embedded host program needs from STAR's core.
#pragma once

#include "star/accelerator.hpp"
#include "star/fixed_point.hpp"
#include "star/hardware_spec.hpp"
#include "star/int16_kernels.hpp"
#include "star/mlp.hpp"
#include "star/selector.hpp"
#include "star/tanh_unit.hpp"
