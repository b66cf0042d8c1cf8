// model_text.hpp: the model's text deserialization (the one translation unit with Pinocchio's serialization).
#include "model_text.hpp"

#include <pinocchio/multibody.hpp>
#include <pinocchio/serialization.hpp>

namespace sfcore {

void load_model_text(pinocchio::Model& model, const std::string& text) { model.loadFromString(text); }

}  // namespace sfcore
