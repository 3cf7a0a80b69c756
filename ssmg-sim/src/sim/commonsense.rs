//! The simulated reasoner's and scorer's own idea of where things are: written apart
//! from the world's placement table, and wrong in places on purpose, as a real model's
//! priors would be. Where it disagrees with `world::PLACEMENT` (documented in
//! `docs/decisions.md`): towels only in bathrooms (the world also has them in laundry
//! rooms); washing machines only in laundry rooms (the world puts some in bathrooms);
//! potted plants mostly in living rooms (the world prefers balconies); chairs in dining
//! rooms and offices (the world also has them in kitchens, balconies, plain rooms);
//! laundry baskets in bedrooms and laundry rooms (the world also on balconies); and it
//! knows nothing of storage boxes in kitchens.

use crate::world::RoomType;

/// How likely a category is in a room type, 0 to 1, by this table.
pub fn likelihood(category: &str, room: RoomType) -> f64 {
    use RoomType as R;
    let table: &[(R, f64)] = match category {
        "bed" | "nightstand" | "wardrobe" | "dresser" => &[(R::Bedroom, 0.95), (R::Room, 0.2)],
        "lamp" => &[(R::Bedroom, 0.6), (R::LivingRoom, 0.6), (R::Office, 0.4)],
        "desk" => &[(R::Office, 0.9), (R::Bedroom, 0.4), (R::Room, 0.4)],
        "office chair" | "filing cabinet" | "printer" | "whiteboard" => &[(R::Office, 0.9)],
        "bookshelf" => &[(R::LivingRoom, 0.6), (R::Office, 0.7), (R::Bedroom, 0.3)],
        "sofa" | "armchair" | "coffee table" | "tv" | "tv stand" => {
            &[(R::LivingRoom, 0.9), (R::Room, 0.2)]
        }
        "potted plant" => &[(R::LivingRoom, 0.7), (R::Office, 0.3), (R::Balcony, 0.3)],
        "refrigerator" | "stove" | "kitchen counter" | "dishwasher" | "microwave" | "kettle" => {
            &[(R::Kitchen, 0.95)]
        }
        "sink" => &[(R::Kitchen, 0.8), (R::Bathroom, 0.3)],
        "dining table" => &[(R::DiningRoom, 0.9), (R::Kitchen, 0.4)],
        "chair" => &[(R::DiningRoom, 0.9), (R::Office, 0.5)],
        "toilet" | "bathtub" | "shower" | "washbasin" | "towel" => &[(R::Bathroom, 0.95)],
        "washing machine" | "dryer" | "ironing board" => &[(R::Laundry, 0.9)],
        "laundry basket" => &[(R::Laundry, 0.7), (R::Bedroom, 0.5)],
        "shelf" | "storage box" | "vacuum cleaner" => &[(R::Storage, 0.8), (R::Room, 0.3)],
        "shoe rack" | "coat rack" => &[(R::Corridor, 0.8)],
        _ => &[],
    };
    table
        .iter()
        .find(|(r, _)| *r == room)
        .map_or(0.05, |(_, p)| *p)
}

/// The room types an object suggests, as weights (what a model infers from "there is
/// a stove here").
pub fn rooms_suggested_by(category: &str) -> Vec<(RoomType, f64)> {
    RoomType::ALL
        .iter()
        .map(|&r| (r, likelihood(category, r)))
        .filter(|(_, p)| *p > 0.1)
        .collect()
}

/// Category names this table knows, longest first (so "office chair" matches before
/// "chair" when reading free text).
pub fn known_categories() -> Vec<&'static str> {
    let mut v: Vec<&'static str> = crate::world::CATEGORIES.iter().map(|c| c.name).collect();
    v.sort_by_key(|s| std::cmp::Reverse(s.len()));
    v
}

/// The known category named first in a text (the longest name where several start at
/// the same place: "office chair" over "chair").
pub fn category_in(text: &str) -> Option<&'static str> {
    let t = text.to_ascii_lowercase();
    known_categories()
        .into_iter()
        .filter_map(|c| t.find(c).map(|at| (at, std::cmp::Reverse(c.len()), c)))
        .min()
        .map(|(_, _, c)| c)
}
