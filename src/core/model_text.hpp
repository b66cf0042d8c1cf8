// A Pinocchio model from its text serialization (pinocchio.Model.saveToString on the Python side): the core's own
// copy of the robot's model. Apart from kinematics.cpp: Boost.Serialization's headers take most of the build's time,
// so the two translation units compile in parallel.
#pragma once

#include <pinocchio/multibody/fwd.hpp>

#include <string>

namespace sfcore {

void load_model_text(pinocchio::Model& model, const std::string& text);

}  // namespace sfcore
