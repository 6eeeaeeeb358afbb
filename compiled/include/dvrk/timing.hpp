// Timing of the compiled period without the Python call around it (bench/compiled.py).
#pragma once

#include "dvrk/controller.hpp"

namespace dvrk {

// Median [ns] of `count` controller periods at (q, v), each timed with a steady clock.
double time_controller_periods(Controller& c, const VecIn& q, const VecIn& v, int count);

}  // namespace dvrk
