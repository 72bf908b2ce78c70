// The process-group interface is core's (core/communicator.hpp, which also
// keeps the name parallel::Communicator), so that core/context.hpp includes
// nothing above core; parallel implements it (process_group.cpp).
#pragma once
#include "core/communicator.hpp"
